"""
A command's manifest on a real folder: what a process wrote into a folder it was given is listed when it ends, empty
folders included, so that starting that folder again deletes all of it and keeps only what a user added.
"""

from __future__ import annotations

from pathlib import Path

from sb3_equivariant.manifest import Manifest

RUN = "runs/EquivMlpPolicy/seed0"
#: The folder rl_zoo3 makes first for a run, before it writes any file
CONFIG = f"{RUN}/zoo/ppo/CartPole-v1_1/CartPole-v1"


def ended_run(folder: Path, *files: str) -> Manifest:
    """A manifest whose run folder was opened, given an empty rl_zoo3 config folder and ``files``, and closed."""
    manifest = Manifest.claim(folder, ("compare",), "the results folder")
    manifest.save()
    manifest.open_folder(folder / RUN)
    (folder / CONFIG).mkdir(parents=True)
    for name in files:
        (folder / name).write_text("written by the run")
    manifest.close_folder(folder / RUN)
    return manifest


def test_an_empty_folder_a_run_left_is_listed_and_deleted_when_the_run_starts_again(tmp_path):
    manifest = ended_run(tmp_path)
    assert CONFIG in Manifest.read(tmp_path).files
    assert manifest.remove(RUN) == []
    assert not (tmp_path / RUN).exists() and (tmp_path / "manifest.json").exists()
    assert CONFIG not in Manifest.read(tmp_path).files


def test_what_a_user_put_into_a_listed_empty_folder_is_kept_and_named(tmp_path):
    manifest = ended_run(tmp_path, f"{RUN}/result.json")
    (tmp_path / CONFIG / "notes.md").write_text("the user's")
    assert manifest.remove(RUN) == [f"{CONFIG}/notes.md"]
    assert (tmp_path / CONFIG / "notes.md").read_text() == "the user's"
    assert not (tmp_path / RUN / "result.json").exists()


def test_overwrite_deletes_the_empty_folders_a_run_left(tmp_path):
    manifest = ended_run(tmp_path, f"{RUN}/result.json")
    (tmp_path / "notes.md").write_text("the user's")
    assert manifest.remove() == ["notes.md"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["manifest.json", "notes.md"]

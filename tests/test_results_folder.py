"""
A comparison's results folder as a user meets it, in real ``sb3-equivariant`` processes: it starts only in a missing,
empty or its own folder, ``--overwrite`` deletes exactly what the comparison wrote (its manifest) and says what it
kept, nothing is deleted through a link, a run's record counts only if it was made with the folder's settings and
holds finite numbers, and a folder that cannot be written is one line naming it.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest
from processes import CLI, cli, mounted, one_line_exit_2, records

from sb3_equivariant.experiments.folder import setting_differences
from sb3_equivariant.experiments.runs import Run, RunKind, finished_result, made_with

pytestmark = pytest.mark.slow

#: One PPO run of 256 steps on CartPole, evaluated twice
TINY = ["compare", "--policies", "MlpPolicy", "--seeds", "1", "--timesteps", "256", "--eval-freq", "128",
        "--eval-episodes", "1", "--jobs", "1", "-params", "n_envs:1", "n_steps:128", "batch_size:64",
        "n_epochs:1"]  # fmt: skip
#: What the comparison writes at the top of its folder
OURS = ["cumulative_returns.csv", "equivariance.csv", "equivariance.pdf", "equivariance.png", "eval_returns.csv",
        "learning_curves.pdf", "learning_curves.png", "manifest.json", "runs", "settings.json", "summary.md",
        "threshold.csv"]  # fmt: skip


def tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` with its content (links as their target)."""
    return {
        str(p.relative_to(folder)): (str(p.readlink()).encode() if p.is_symlink() else p.read_bytes())
        for p in sorted(folder.rglob("*"))
        if p.is_file() or p.is_symlink()
    }


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A finished comparison of ``TINY``."""
    cwd = tmp_path_factory.mktemp("finished")
    done = cli(*TINY, "--out", "out", cwd=cwd)
    assert done.returncode == 0, done.stderr
    return cwd / "out"


@pytest.fixture
def comparison(finished, tmp_path) -> Path:
    shutil.copytree(finished, tmp_path / "out", symlinks=True)
    return tmp_path / "out"


# ------------------------------------------------------------------------------------ where a comparison starts
@pytest.mark.parametrize("overwrite", [[], ["--overwrite"]])
def test_a_folder_of_the_users_is_refused_with_or_without_overwrite_and_keeps_everything(tmp_path, overwrite):
    project = tmp_path / "project"
    project.mkdir()
    for name in ("README.md", "CHANGELOG.md", "measurements.csv", "logo.png", "paper.pdf"):
        (project / name).write_text(f"the user's {name}")
    before = tree(project)
    done = cli(*TINY, "--out", "project", *overwrite, cwd=tmp_path)
    assert one_line_exit_2(done) and "is not empty and was not made by compare" in done.stderr, done.stderr
    assert "project" in done.stderr and ".lock" not in done.stderr
    assert tree(project) == before and not (project / ".lock").exists()


def test_a_comparison_starts_in_an_empty_folder_and_leaves_no_lock(tmp_path):
    (tmp_path / "out").mkdir()
    done = cli(*TINY, "--out", "out", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == OURS


def test_another_command_does_not_continue_a_comparisons_folder(comparison):
    before = tree(comparison)
    done = cli("generalize", "--algo", "ppo", "--env", "CartPole-v1", "--out", "out", cwd=comparison.parent)
    assert one_line_exit_2(done) and "was not made by generalize" in done.stderr, done.stderr
    assert tree(comparison) == before


# ------------------------------------------------------------------------------------ --overwrite
def test_overwrite_deletes_what_the_comparison_wrote_and_keeps_what_the_user_added(comparison):
    run = comparison / "runs" / "MlpPolicy" / "seed0"
    added = {
        "notes.md": "mine",
        "my_analysis.csv": "a,b",
        "my_figure.png": "png",
        "runs/MlpPolicy/seed0.backup/result.json": "{}",
        "runs/MlpPolicy/seed0/my_notes.txt": "why seed 0 is odd",
    }
    for name, content in added.items():
        (comparison / name).parent.mkdir(parents=True, exist_ok=True)
        (comparison / name).write_text(content)
    old_record = (run / "result.json").read_text()
    done = cli(*TINY, "--out", "out", "--overwrite", cwd=comparison.parent)
    assert done.returncode == 0, done.stderr
    assert "1 run: 0 already finished, 1 to go" in done.stdout
    assert all((comparison / name).read_text() == content for name, content in added.items())
    kept = next(line for line in done.stdout.splitlines() if line.startswith("--overwrite kept"))
    assert all(name.replace("/result.json", "") in kept for name in added), kept
    assert (run / "result.json").read_text() != old_record  # the run was made again
    assert sorted(p.name for p in comparison.iterdir()) == sorted([*OURS, "notes.md", "my_analysis.csv", "my_figure.png"])


def test_overwrite_through_a_linked_runs_folder_is_refused_before_anything_is_deleted(comparison, tmp_path):
    elsewhere = tmp_path / "disk" / "runs"
    elsewhere.parent.mkdir()
    shutil.move(comparison / "runs", elsewhere)
    (comparison / "runs").symlink_to(elsewhere)
    before, runs_before = tree(comparison), tree(elsewhere)
    done = cli(*TINY, "--out", "out", "--overwrite", cwd=comparison.parent)
    assert one_line_exit_2(done) and "runs is a symbolic link" in done.stderr and "Nothing was deleted" in done.stderr
    assert tree(comparison) == before and tree(elsewhere) == runs_before
    resumed = cli(*TINY, "--out", "out", cwd=comparison.parent)  # the folder still resumes
    assert resumed.returncode == 0 and "1 already finished, 0 to go" in resumed.stdout, resumed.stderr


def test_a_file_a_user_put_into_a_run_that_runs_again_is_kept_by_every_later_start(comparison):
    run = comparison / "runs" / "MlpPolicy" / "seed0"
    (run / "result.json").unlink()  # the run is trained again
    (run / "my_notes.txt").write_text("why seed 0 is odd")
    done = cli(*TINY, "--out", "out", cwd=comparison.parent)
    assert done.returncode == 0 and "1 run: 0 already finished, 1 to go" in done.stdout, done.stderr
    assert "runs/MlpPolicy/seed0/my_notes.txt" in done.stdout  # kept, and said so
    manifest = json.loads((comparison / "manifest.json").read_text())
    assert "runs/MlpPolicy/seed0/my_notes.txt" not in manifest["files"] and manifest["kept"] == []
    done = cli(*TINY, "--out", "out", "--overwrite", cwd=comparison.parent)
    assert done.returncode == 0, done.stderr
    assert (run / "my_notes.txt").read_text() == "why seed 0 is odd" and (run / "result.json").exists()


@pytest.mark.parametrize("entry", [{"files": ["../victim.txt"]}, {"files": ["/tmp/x"]}, {"open": [".."]}])
def test_a_manifest_naming_a_path_outside_its_folder_is_refused_and_nothing_is_deleted(comparison, entry):
    (comparison.parent / "victim.txt").write_text("the user's")
    path = comparison / "manifest.json"
    manifest = json.loads(path.read_text())
    path.write_text(json.dumps({**manifest, **{key: manifest[key] + value for key, value in entry.items()}}))
    before = tree(comparison)
    done = cli(*TINY, "--out", "out", "--overwrite", cwd=comparison.parent)
    assert one_line_exit_2(done) and "names a path outside the folder" in done.stderr, done.stderr
    assert tree(comparison) == before and (comparison.parent / "victim.txt").read_text() == "the user's"


def test_outputs_of_an_earlier_call_that_a_call_without_finished_runs_did_not_write_are_deleted(tmp_path):
    conf = tmp_path / "ppo.yml"  # 63 units: fine for MlpPolicy, not a multiple of the group's order for EquivMlpPolicy
    text = (Path(__file__).resolve().parent.parent / "hyperparams" / "ppo.yml").read_text()
    conf.write_text(text.replace("CartPole-v1:\n", "CartPole-v1:\n  policy_kwargs: 'dict(net_arch=[63])'\n", 1))
    done = cli(*TINY, "--conf", str(conf), "--out", "out", cwd=tmp_path)
    assert done.returncode == 0 and (tmp_path / "out" / "learning_curves.png").exists(), done.stderr
    (tmp_path / "out" / "notes.md").write_text("mine")
    done = cli(TINY[0], "--policies", "EquivMlpPolicy", *TINY[3:], "--conf", str(conf), "--out", "out", cwd=tmp_path)
    assert done.returncode == 1 and "No run finished." in (tmp_path / "out" / "summary.md").read_text()
    left = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert left == ["manifest.json", "notes.md", "runs", "settings.json", "summary.md"], left
    assert "learning_curves.png" not in json.loads((tmp_path / "out" / "manifest.json").read_text())["files"]


# ------------------------------------------------------------------------------------ what a record must prove
def test_a_run_copied_from_a_comparison_with_another_budget_is_run_again(comparison, tmp_path):
    larger = tmp_path / "larger"
    done = cli(*TINY[:5], "--timesteps", "512", *TINY[7:], "--out", str(larger), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    shutil.rmtree(comparison / "runs" / "MlpPolicy" / "seed0")
    shutil.copytree(larger / "runs" / "MlpPolicy" / "seed0", comparison / "runs" / "MlpPolicy" / "seed0")
    done = cli(*TINY, "--out", "out", cwd=comparison.parent)
    assert done.returncode == 0, done.stderr
    assert "it was made with timesteps 512, now 256): running it again" in done.stdout
    assert records(comparison)["MlpPolicy/seed0"]["eval_timesteps"] == [128, 256]
    assert "256 steps" in (comparison / "summary.md").read_text()


@pytest.mark.parametrize(
    ("damage", "why"),
    [
        ({"eval_returns": [float("nan"), 1.0]}, "its eval_returns.0 is not a finite number"),
        ({"eval_returns": [1.0, float("inf")]}, "its eval_returns.1 is not a finite number"),
        ({"timesteps": float("inf")}, "its timesteps is not a finite number"),
        ({"episodes": {"timestep": [1, 2], "return": [1.0]}}, "its episodes log has columns of different lengths"),
    ],
)
def test_a_record_with_numbers_that_are_not_finite_or_ragged_columns_is_run_again(comparison, damage, why):
    path = comparison / "runs" / "MlpPolicy" / "seed0" / "result.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), **damage}))  # NaN and Infinity, as Python's json writes
    done = cli(*TINY, "--out", "out", cwd=comparison.parent)
    assert done.returncode == 0, done.stderr
    assert f"{path.relative_to(comparison.parent)} is not counted ({why}): running it again" in done.stdout
    record = records(comparison)["MlpPolicy/seed0"]
    assert all(math.isfinite(v) for v in record["eval_returns"]) and math.isfinite(record["timesteps"])


def test_a_record_of_an_earlier_version_says_so(tmp_path, capsys):
    settings = {"command": "compare", "version": "0", "arms": {"a": {}}}
    run = Run("a", 0, tmp_path)
    run.dir.mkdir(parents=True)
    record = {"arm": "a", "seed": 0, "status": "finished", "eval_timesteps": [1], "eval_returns": [1.0], "wall_time": 1.0}
    run.record.write_text(json.dumps(record))
    kind = RunKind(command=lambda r: [], read=lambda r: {}, incomplete=lambda r: None, progress=lambda r: None, budget=1)
    assert finished_result(run, kind, made_with(settings, "a")) is None
    assert "does not say what it was made with" in capsys.readouterr().out
    run.record.write_text(json.dumps({**record, "made_with": made_with(settings, "a")}))
    assert finished_result(run, kind, made_with(settings, "a")) is not None
    other = {**settings, "hyperparams": {"learning_rate": "0.1"}}  # same budget, other hyperparameters
    assert finished_result(run, kind, made_with(other, "a")) is None
    assert "it was made with other settings" in capsys.readouterr().out


# ------------------------------------------------------------------------------------ messages
def test_a_difference_of_type_only_names_the_types():
    assert setting_differences({"timesteps": "512", "arms": {}}, {"timesteps": 512, "arms": {}}) == [
        "timesteps was '512' (str), now 512 (int)"
    ]


def test_settings_json_as_a_folder_is_one_line(comparison):
    (comparison / "settings.json").unlink()
    (comparison / "settings.json").mkdir()
    done = cli(*TINY, "--out", "out", cwd=comparison.parent)
    assert one_line_exit_2(done) and "out/settings.json" in done.stderr, done.stderr


def test_an_out_that_is_a_file_or_inside_one_is_one_line_naming_it(tmp_path):
    (tmp_path / "out").write_text("a file")
    done = cli(*TINY, "--out", "out", cwd=tmp_path)
    assert one_line_exit_2(done) and "out is a file, not a folder" in done.stderr and ".lock" not in done.stderr
    assert (tmp_path / "out").read_text() == "a file"
    for command in ([*TINY, "--out", "out/sub"], ["dt-train", "--dataset", "test/x-v0", "--out", "out/sub"]):
        done = cli(*command, cwd=tmp_path)
        assert one_line_exit_2(done) and "out/sub cannot be written: " in done.stderr and "out is a file" in done.stderr
    assert (tmp_path / "out").read_text() == "a file"


@pytest.mark.parametrize(
    ("prepare", "message"),
    [
        ("mount -o remount,ro {disk}", "Read-only file system"),
        ("head -c 2M /dev/zero > {disk}/filler 2>/dev/null; ", "No space left on device"),
    ],
)
def test_a_results_folder_that_cannot_be_written_is_one_line_naming_it(tmp_path, prepare, message):
    command = " ".join([*CLI, *TINY, "--out", str(tmp_path / "disk" / "out")])
    done = mounted(tmp_path, prepare.format(disk=tmp_path / "disk") + (" && " if "remount" in prepare else "") + command)
    assert one_line_exit_2(done) and message in done.stderr, done.stderr
    assert f"{tmp_path / 'disk' / 'out'} cannot be written" in done.stderr and ".lock" not in done.stderr

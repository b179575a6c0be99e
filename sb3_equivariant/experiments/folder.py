"""
A comparison's output folder: its settings (``settings.json``, checked against every later command on the folder),
its lock (one process at a time), its manifest (what the comparison wrote there), what each run's record must have
been made with, and ``--overwrite``, which deletes what the comparison wrote and nothing else.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

from sb3_equivariant.errors import UserError
from sb3_equivariant.experiments.records import Settings
from sb3_equivariant.experiments.runs import made_with
from sb3_equivariant.files import FolderBusyError, FolderLock, atomic_write
from sb3_equivariant.manifest import MANIFEST, Manifest

SETTINGS = "settings.json"


def _json(value):
    return json.loads(json.dumps(value))


def setting_differences(stored: Mapping[str, Any], current: Mapping[str, Any]) -> list[str]:
    """
    The settings that differ, as ``name was old, now new``. Arms are compared where both have them: adding an arm or a
    seed extends a comparison.
    """
    differences = []
    for key in sorted((set(stored) | set(current)) - {"arms"}):
        old, new = stored.get(key), current.get(key)
        if old != new:
            scalar = all(isinstance(v, (int, float, str, bool, type(None))) for v in (old, new))
            if not scalar:
                differences.append(f"{key} differs")
            elif str(old) == str(new):  # the same text, other types: say them
                differences.append(f"{key} was {old!r} ({type(old).__name__}), now {new!r} ({type(new).__name__})")
            else:
                differences.append(f"{key} was {old}, now {new}")
    stored_arms, current_arms = stored.get("arms", {}), current.get("arms", {})
    for arm in sorted(set(stored_arms) & set(current_arms)):
        if stored_arms[arm] != current_arms[arm]:
            differences.append(f"the settings of arm {arm} differ")
    return differences


#: The commands whose output folders this runner writes (``settings["command"]``)
COMMANDS = ("compare", "generalize", "dt-compare")
#: What a comparison writes beside ``runs/`` and its settings: the summary, CSVs and figures
OUTPUTS = ("*.md", "*.csv", "*.png", "*.pdf")
WHAT = "the results folder"


def read_settings(out: Path) -> Settings | None:
    """
    The settings stored in a results folder (``None`` if it has none); ``UserError`` naming the file for one that is
    not a comparison's settings.
    """
    path = out / SETTINGS
    if not path.exists():
        return None
    fix = "if the folder is a comparison's, --overwrite deletes what it wrote and starts again; else use another --out"
    try:
        stored = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise UserError(f"{path} is damaged ({error}): {fix}") from None
    except OSError as error:
        raise UserError(f"{path} cannot be read ({error.strerror}): {fix}") from None
    if not isinstance(stored, dict) or stored.get("command") not in COMMANDS or not isinstance(stored.get("arms"), dict):
        raise UserError(f"{path} is not the settings file of a comparison: {fix}")
    return cast(Settings, stored)


@dataclass
class ResultsFolder:
    """
    A comparison's output folder while its lock is held: its settings, its manifest (what the comparison wrote), and
    what a run's folder goes through.

    :param path: The folder
    :param settings: The comparison's settings, as stored
    :param manifest: What the comparison wrote there
    """

    path: Path
    settings: Settings
    manifest: Manifest

    def made_with(self, arm: str) -> dict[str, Any]:
        return made_with(self.settings, arm)

    def begin_run(self, folder: Path) -> None:
        """Delete what an earlier attempt of a run wrote into its folder (saying what stays) and open it for this one."""
        kept = self.manifest.remove(str(Path(folder).relative_to(self.path)))
        if kept:
            print(f"kept in {self.path}, not written by the comparison: {', '.join(kept)}", flush=True)
        self.manifest.open_folder(folder)

    def end_run(self, folder: Path) -> None:
        """The run writing ``folder`` has ended, whatever its outcome: what it wrote is listed."""
        self.manifest.close_folder(folder)

    @contextlib.contextmanager
    def outputs(self) -> Iterator[None]:
        """
        Within the block the summary, CSVs and figures are (re)written: those it wrote are listed afterwards, and those
        an earlier call wrote that it did not write again (a figure of runs this call did not aggregate) are deleted.
        """

        def written() -> dict[str, tuple[int, int]]:
            found = {}
            for pattern in OUTPUTS:
                for path in self.path.glob(pattern):
                    if path.is_file() and not path.is_symlink():
                        stat = path.stat()
                        found[path.name] = (stat.st_ino, stat.st_mtime_ns)
            return found

        before = written()
        try:
            yield
        finally:
            after = written()
            self.manifest.add(*(self.path / name for name, key in after.items() if before.get(name) != key))
        for name in sorted(name for name, key in before.items() if after.get(name) == key and name in self.manifest.files):
            self.manifest.remove(name)


def check_folder(out: Path, command: str) -> None:
    """
    ``UserError`` if ``command`` may not write the output folder (``claim_folder``) or another process writes it now:
    said before a backend (Ray) is started, and nothing is created.
    """
    try:
        FolderLock(Path(out), WHAT).check_free()
    except FolderBusyError as error:
        raise UserError(str(error)) from None
    claim_folder(Path(out), command)


def claim_folder(out: Path, command: str) -> Manifest:
    """
    The manifest of a results folder that ``command`` may write: missing, empty, or one it made (``UserError``
    otherwise, before anything is created). A comparison folder of an earlier version, which kept no manifest, is
    refused too: its runs do not say what they were made with.
    """
    if (out / SETTINGS).is_file() and not (out / MANIFEST).exists():
        raise UserError(
            f"{out} was made by an earlier version of sb3-equivariant, which did not record what its runs were made with "
            "and what it wrote: nothing was changed; use another --out (or delete the folder yourself)"
        )
    return Manifest.claim(out, (command,), WHAT)


def _start(out: Path, settings: Settings, manifest: Manifest, overwrite: bool) -> Settings:
    """Clear the folder for ``--overwrite`` (what the comparison wrote), check and store ``settings``."""
    if overwrite and manifest.written():
        manifest.restart()
    stored = read_settings(out) if manifest.written() else None
    if stored is not None:
        differences = setting_differences(stored, settings)
        if differences:
            raise UserError(
                f"{out} holds runs made with other settings: {'; '.join(differences)}. Use a new --out, or "
                "--overwrite to delete them and start again"
            )
        settings["arms"] = {**stored.get("arms", {}), **settings.get("arms", {})}
    manifest.add(out / SETTINGS)
    atomic_write(out / SETTINGS, json.dumps(settings, indent=1, sort_keys=True))
    return settings


@contextlib.contextmanager
def output_folder(out: Path, settings: Settings, overwrite: bool = False) -> Iterator[ResultsFolder]:
    """
    Hold the lock of the output folder for the block, and make sure its runs were made with ``settings``. A folder
    that is not missing, empty or this command's own results folder is refused before anything is created.

    :param out: The output folder (created if missing)
    :param settings: The comparison's settings (JSON-serialisable); ``settings["arms"]`` (arm to its settings) may
        grow from one call to the next, every other entry must stay the same
    :param overwrite: Delete what the comparison wrote there first (never what it did not write)
    """
    out, settings = Path(out), _json(settings)
    claim_folder(out, settings["command"])
    try:
        lock = FolderLock(out, WHAT).acquire()
    except FolderBusyError as error:
        raise UserError(str(error)) from None
    except OSError as error:
        raise UserError(f"{WHAT} {out} cannot be written: {error.strerror}") from None
    try:
        manifest = claim_folder(out, settings["command"])  # again, now that no other process writes it
        try:
            settings = _start(out, settings, manifest, overwrite)
        except OSError as error:
            raise UserError(f"{WHAT} {out} cannot be written: {error.strerror} ({error.filename})") from None
        yield ResultsFolder(out, settings, manifest)
    finally:
        lock.release()

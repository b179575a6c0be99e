"""
A comparison's output folder: its settings (``settings.json``, checked against every later command on the folder),
its lock (one process at a time), and ``--overwrite``, which clears what a comparison writes and nothing else.
"""

from __future__ import annotations

import contextlib
import json
import shutil
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, cast

from sb3_equivariant.errors import UserError
from sb3_equivariant.experiments.records import Settings
from sb3_equivariant.files import FolderBusyError, FolderLock, atomic_write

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
            differences.append(f"{key} was {old}, now {new}" if scalar else f"{key} differs")
    stored_arms, current_arms = stored.get("arms", {}), current.get("arms", {})
    for arm in sorted(set(stored_arms) & set(current_arms)):
        if stored_arms[arm] != current_arms[arm]:
            differences.append(f"the settings of arm {arm} differ")
    return differences


#: The commands whose output folders this runner writes (``settings["command"]``)
COMMANDS = ("compare", "generalize", "dt-compare")
#: What a comparison writes beside ``runs/`` and its settings: the summary, CSVs and figures
OUTPUTS = ("*.md", "*.csv", "*.png", "*.pdf")


def read_settings(out: Path) -> Settings | None:
    """
    The settings stored in a results folder (``None`` if it has none); ``UserError`` naming the file for one that is
    not a comparison's settings.
    """
    path = out / SETTINGS
    if not path.exists():
        return None
    fix = "if the folder is a comparison's, --overwrite deletes it and starts again; else use another --out"
    try:
        stored = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise UserError(f"{path} is damaged ({error}): {fix}") from None
    if not isinstance(stored, dict) or stored.get("command") not in COMMANDS or not isinstance(stored.get("arms"), dict):
        raise UserError(f"{path} is not the settings file of a comparison: {fix}")
    return cast(Settings, stored)


def _is_comparison(out: Path) -> str | None:
    """Why ``out`` is not a folder a comparison made (``None`` if it is one): only such a folder may be cleared."""
    try:
        if read_settings(out) is None:
            return f"it has no {SETTINGS}"
    except UserError:
        return f"its {SETTINGS} is not a comparison's"
    runs = out / "runs"
    if runs.exists():
        strays = [p for p in runs.iterdir() if not p.is_dir() or any(not s.name.startswith("seed") for s in p.iterdir())]
        if strays:
            return f"{strays[0]} is not a run of a comparison"
    return None


def _clear(out: Path) -> None:
    """Delete what a comparison wrote into ``out`` (refused for a folder that is not a comparison's, and nothing else)."""
    if not any(p.name != ".lock" for p in out.iterdir()):
        return
    why = _is_comparison(out)
    if why is not None:
        raise UserError(f"--overwrite: {out} is not a comparison's results folder ({why}); nothing was deleted")
    shutil.rmtree(out / "runs", ignore_errors=True)
    for pattern in OUTPUTS:
        for path in out.glob(pattern):
            if path.is_file():
                path.unlink()
    (out / SETTINGS).unlink()


def check_folder_free(out: Path) -> None:
    """``UserError`` if another process writes the output folder now: said before a backend (Ray) is started."""
    try:
        FolderLock(Path(out), "the results folder").check_free()
    except FolderBusyError as error:
        raise UserError(str(error)) from None


@contextlib.contextmanager
def output_folder(out: Path, settings: Settings, overwrite: bool = False) -> Iterator[Path]:
    """
    Hold the lock of the output folder for the block, and make sure its runs were made with ``settings``.

    :param out: The output folder (created if missing)
    :param settings: The comparison's settings (JSON-serialisable); ``settings["arms"]`` (arm to its settings) may
        grow from one call to the next, every other entry must stay the same
    :param overwrite: Delete what the folder holds first
    """
    out = Path(out)
    try:
        lock = FolderLock(out, "the results folder").acquire()
    except FolderBusyError as error:
        raise UserError(str(error)) from None
    try:
        path, settings = out / SETTINGS, _json(settings)
        if overwrite:
            _clear(out)
        stored = read_settings(out)
        if stored is not None:
            differences = setting_differences(stored, settings)
            if differences:
                raise UserError(
                    f"{out} holds runs made with other settings: {'; '.join(differences)}. Use a new --out, or "
                    "--overwrite to delete them and start again"
                )
            settings["arms"] = {**stored.get("arms", {}), **settings.get("arms", {})}
        elif (out / "runs").exists():
            raise UserError(f"{out} holds runs but no {SETTINGS} to check them against: use a new --out, or --overwrite")
        atomic_write(path, json.dumps(settings, indent=1, sort_keys=True))
        yield out
    finally:
        lock.release()

"""
Folders that a command writes as its own. Its ``manifest.json`` lists every file the command wrote there and the
folders whose whole content is a process's it started, so that starting again deletes exactly those and nothing a user
added; a folder that is neither missing, empty nor the command's own is never written.
"""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

from sb3_equivariant.errors import UserError
from sb3_equivariant.files import atomic_write

MANIFEST = "manifest.json"
#: What the manifests of this package say wrote them
WRITER = "sb3-equivariant"
#: Entries of a folder that do not make it anybody's: its lock
IGNORED = (".lock",)


def _entries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name not in IGNORED)


def _inside(relative: str) -> bool:
    """Whether a manifest's path names something inside its folder: relative, no ``..``, not the folder itself."""
    path = Path(relative)
    return bool(relative) and not path.is_absolute() and ".." not in path.parts and str(path) != "."


def _written_under(folder: Path) -> list[Path]:
    """Every file, link and empty folder under ``folder``, without following links."""
    found = []
    for root, dirs, files in os.walk(folder):
        found += [Path(root) / name for name in files]
        found += [Path(root) / name for name in dirs if (Path(root) / name).is_symlink()]
        if not dirs and not files and Path(root) != Path(folder):
            found.append(Path(root))
    return found


def _check_writable(place: Path, folder: Path, what: str) -> None:
    """
    ``UserError`` if files cannot be made in the existing folder ``place`` (the output ``folder`` or its nearest
    existing parent): a read-only file system, or permissions. Said before any work, not when the first file is written.
    """
    if os.statvfs(place).f_flag & os.ST_RDONLY:
        reason = errno.EROFS
    elif not os.access(place, os.W_OK | os.X_OK):
        reason = errno.EACCES
    else:
        return
    raise UserError(f"{what} {folder} cannot be written: {os.strerror(reason)} ({place}); choose another")


class Manifest:
    """
    What ``command`` wrote into ``folder``: ``files`` (paths relative to the folder, the empty folders a process left
    too) and ``open`` folders (written by a process in flight, or one that ended unseen: all of their content is the
    command's but what was there when it was opened, ``kept``). Every change is saved at once, before the files it
    announces are written, so a crash never leaves a file of the command's unlisted.

    :param folder: The folder
    :param command: The command that writes it (``compare``, ``dt-train``, ...)
    """

    def __init__(
        self, folder: Path, command: str, files: set[str] | None = None, open_: set[str] | None = None,
        kept: set[str] | None = None,
    ) -> None:  # fmt: skip
        self.folder, self.command = Path(folder), command
        self.files, self.open, self.kept = set(files or ()), set(open_ or ()), set(kept or ())

    @property
    def path(self) -> Path:
        return self.folder / MANIFEST

    @classmethod
    def read(cls, folder: Path) -> Manifest | None:
        """
        The folder's manifest, ``None`` if it has none, one that this package did not write, or one naming a path
        outside the folder (absolute or through ``..``), whose deletion could reach another folder.
        """
        try:
            data = json.loads((Path(folder) / MANIFEST).read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(data, dict) or data.get("written_by") != WRITER or not isinstance(data.get("command"), str):
            return None
        files, open_, kept = data.get("files"), data.get("open"), data.get("kept", [])
        if not (isinstance(files, list) and isinstance(open_, list) and isinstance(kept, list)):
            return None
        if not all(isinstance(p, str) and _inside(p) for p in files + open_ + kept):
            return None
        return cls(Path(folder), data["command"], set(files), set(open_), set(kept))

    @classmethod
    def claim(cls, folder: Path, commands: tuple[str, ...], what: str) -> Manifest:
        """
        The manifest to write ``folder`` with: the folder's own if one of ``commands`` made it, a new one (for
        ``commands[0]``, not yet saved) if it is missing or empty; ``UserError`` for any other folder, and for one
        that cannot be written (nothing is created or changed).

        :param folder: The folder
        :param commands: The commands whose folders may be continued
        :param what: What the folder is, for the message (``the results folder``)
        """
        folder = Path(folder)
        if folder.exists() and not folder.is_dir():
            raise UserError(f"{what} {folder} is a file, not a folder: choose a folder that is missing or empty")
        if not folder.exists():
            ancestor = next(p for p in folder.absolute().parents if p.exists())
            if not ancestor.is_dir():
                raise UserError(f"{what} {folder} cannot be written: {ancestor} is a file, not a folder; choose another")
            _check_writable(ancestor, folder, what)
            return cls(folder, commands[0])
        _check_writable(folder, folder, what)
        if not _entries(folder):
            return cls(folder, commands[0])
        own = cls.read(folder)
        if own is None or own.command not in commands:
            if own is not None:
                maker = f"its {MANIFEST} is {own.command}'s"
            elif (folder / MANIFEST).exists():
                maker = f"its {MANIFEST} is not one this package wrote, or names a path outside the folder"
            else:
                maker = "no " + MANIFEST
            raise UserError(
                f"{what} {folder} is not empty and was not made by {' or '.join(commands)} ({maker}): nothing was "
                "changed; choose a folder that is missing or empty"
            )
        return own

    def save(self) -> None:
        self.files.add(MANIFEST)
        data = {"written_by": WRITER, "command": self.command, "files": sorted(self.files), "open": sorted(self.open),
                "kept": sorted(self.kept)}  # fmt: skip
        atomic_write(self.path, json.dumps(data, indent=1))

    def _relative(self, path: Path) -> str:
        return str(Path(path).relative_to(self.folder))

    def add(self, *paths: Path) -> None:
        """Announce files about to be written (paths inside the folder)."""
        self.files.update(self._relative(p) for p in paths)
        self.save()

    def open_folder(self, folder: Path) -> None:
        """
        Announce a folder that a process writes: all of its content is the command's until ``close_folder``, but for
        what is in it now (a user's files, which are ``kept``).
        """
        self.kept.update(self._relative(p) for p in (_written_under(Path(folder)) if Path(folder).is_dir() else []))
        self.open.add(self._relative(folder))
        self.save()
        Path(folder).mkdir(parents=True, exist_ok=True)

    def _written(self, relative: str) -> list[str]:
        """What the command wrote into its open folder ``relative``: all of its content but the ``kept``."""
        found = (self._relative(p) for p in _written_under(self.folder / relative))
        return [p for p in found if p not in self.kept]

    def _forget_kept(self, *folders: str) -> None:
        """Drop what was kept in ``folders`` (no longer open: what stays in them is a user's, and unlisted)."""
        self.kept = {p for p in self.kept if not any(p.startswith(folder + "/") for folder in folders)}

    def close_folder(self, folder: Path) -> None:
        """The process writing ``folder`` has ended: list what it wrote (its empty folders too)."""
        relative = self._relative(folder)
        if relative in self.open:
            self.open.discard(relative)
            self.files.update(self._written(relative))
            self._forget_kept(relative)
            self.save()

    def written(self) -> bool:
        """Whether the command wrote anything here yet (beside this manifest)."""
        return bool(self.files - {MANIFEST} or self.open)

    def restart(self) -> None:
        """Delete everything the command wrote here (``--overwrite``), saying so and what stays."""
        kept = self.remove()
        print(f"--overwrite deleted what {self.command} wrote into {self.folder}", flush=True)
        if kept:
            print(f"--overwrite kept what {self.command} did not write: {', '.join(kept)}", flush=True)

    def _links(self, paths: list[str]) -> str | None:
        """The first link on the way to one of ``paths`` (inside the folder), or ``None``."""
        for relative in paths:
            step = self.folder
            for part in Path(relative).parts[:-1]:
                step = step / part
                if step.is_symlink():
                    return str(step)
        return None

    def _refuse_links(self, files: list[str], folders: list[str]) -> None:
        """``UserError`` before anything is deleted if a link is on the way to one of ``files`` or into ``folders``."""
        link = self._links(files + [f + "/x" for f in folders])
        if link is not None:
            raise UserError(
                f"{link} is a symbolic link: only what is inside {self.folder} is deleted, never through a link. Nothing "
                "was deleted; remove the link (what it points to stays) or choose another folder"
            )

    def remove(self, under: str = "") -> list[str]:
        """
        Delete what the command wrote (all of it, or what is ``under`` one of its folders) and the folders left empty;
        refused before anything is deleted if a link is on the way. The manifest itself stays (re-saved without them).

        :param under: A folder relative to the folder (default: everything)
        :return: What stays in the folders emptied (relative paths): files and folders the command did not write
        """
        inside = (lambda p: p == under or p.startswith(under + "/")) if under else (lambda p: p != MANIFEST)
        files, folders = sorted(filter(inside, self.files)), sorted(filter(inside, self.open))
        self._refuse_links(files, folders)
        written = [p for relative in folders if (self.folder / relative).is_dir() for p in self._written(relative)]
        for path in (self.folder / relative for relative in files + written):
            if path.is_symlink() or path.is_file():
                path.unlink()
        self.files -= set(files)
        self.open -= set(folders)
        self._forget_kept(*folders)
        self.save()
        kept = self._prune(set(files + folders + written))
        if under:
            return sorted(filter(inside, kept))
        tops = {Path(p).parts[0] for p in files + folders}  # and what the user keeps beside the command's files
        return sorted(kept + [e for e in _entries(self.folder) if e != MANIFEST and e not in tops])

    def _prune(self, paths: set[str]) -> list[str]:
        """Delete the now-empty folders among ``paths`` and their parents (deepest first); returns what keeps the others."""
        candidates = {str(p) for q in paths for p in [Path(q), *Path(q).parents] if str(p) != "."}
        kept: list[str] = []
        for relative in sorted(candidates, key=lambda p: -len(Path(p).parts)):
            path = self.folder / relative
            if not path.is_dir() or path.is_symlink():
                continue
            entries = _entries(path)
            if entries:
                kept += [f"{relative}/{e}" for e in entries if f"{relative}/{e}" not in candidates]
            else:
                path.rmdir()
        return kept

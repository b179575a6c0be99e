"""
Files a reader never sees half-written (``atomic_write``, ``atomic_path``), folders that one process at a time may
write (``FolderLock``) and the data files the package ships (``package_file``).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import TextIO


def package_file(name: str) -> Path:
    """
    A YAML file of the package's ``hyperparams`` (``ppo.yml``, ``dt.yml``, ...), wherever the package is installed.

    :param name: The file name
    """
    return Path(str(resources.files("sb3_equivariant.hyperparams") / name))


def _umask() -> int:
    """The process's umask (read by setting it, and set back at once)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """
    A temporary path beside ``path`` to write to; renamed onto ``path`` in one step when the block ends without an
    error, removed otherwise. Readers see the old file or the complete new one, never a part.

    :param path: The file to write
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, partial = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    os.close(fd)
    try:
        yield Path(partial)
        # mkstemp makes the file 0600; the result gets the mode any new file gets here (0666 under the umask)
        os.chmod(partial, 0o666 & ~_umask())
        os.replace(partial, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(partial)


def atomic_write(path: str | Path, content: str | bytes) -> None:
    """
    Write ``content`` to ``path`` atomically (see ``atomic_path``).

    :param path: The file
    :param content: Text (UTF-8) or bytes
    """
    with atomic_path(path) as partial:
        if isinstance(content, bytes):
            partial.write_bytes(content)
        else:
            partial.write_text(content, encoding="utf-8")


class FolderBusyError(RuntimeError):
    """Another process holds the lock of a folder."""


class FolderLock:
    """
    An exclusive lock on a folder (``flock`` on its ``.lock`` file, deleted on release), for one writer at a time. The
    kernel releases it when the holder exits, however it exits, so a crash never leaves a folder locked (only the file).

    :param folder: The folder (created if missing)
    :param what: What the folder is, for the message a second process gets
    """

    def __init__(self, folder: str | Path, what: str = "folder") -> None:
        self.folder, self.what = Path(folder), what
        self._file: TextIO | None = None

    def acquire(self, wait: bool = False) -> FolderLock:
        """
        Take the lock, or raise ``FolderBusyError`` naming the process that holds it.

        :param wait: Wait for the holder to release it instead of raising
        """
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / ".lock"
        while True:
            handle = open(path, "a+")  # held until release
            try:
                fcntl.flock(handle, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                handle.seek(0)
                holder = handle.read().strip() or "another process"
                handle.close()
                raise FolderBusyError(
                    f"{self.what} {self.folder} is in use by {holder}: wait for it to finish, or choose another folder"
                ) from None
            try:  # the holder before may have deleted the file it released: the lock is on the file at the path
                current = os.stat(path).st_ino
            except FileNotFoundError:
                current = None
            if current == os.fstat(handle.fileno()).st_ino:
                break
            handle.close()
        self._file = handle
        try:
            handle.seek(0)
            handle.truncate()
            handle.write(f"process {os.getpid()}")
            handle.flush()
        except OSError:  # a full disk: no lock, and no lock file left behind
            self.release()
            raise
        return self

    def check_free(self) -> None:
        """``FolderBusyError`` if another process holds the lock now (nothing is created; the lock is not kept)."""
        try:
            handle = open(self.folder / ".lock")
        except (FileNotFoundError, NotADirectoryError):  # no lock, or no folder: nothing holds it
            return
        with handle:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = handle.read().strip() or "another process"
                raise FolderBusyError(
                    f"{self.what} {self.folder} is in use by {holder}: wait for it to finish, or choose another folder"
                ) from None

    def release(self) -> None:
        """Release the lock and delete its file (while still held, so that no other process holds a deleted file)."""
        if self._file is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.folder / ".lock")
            self._file.close()  # closing the file releases the flock
            self._file = None

    def __enter__(self) -> FolderLock:
        return self if self._file is not None else self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()

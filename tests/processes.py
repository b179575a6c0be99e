"""
The package as a user's shell meets it, for the tests that run it so: the ``sb3-equivariant`` command in a real child
process, the records a comparison leaves, and the processes it starts.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

#: The command line of ``sb3-equivariant`` (this interpreter, so the installed package under test)
CLI = [sys.executable, "-m", "sb3_equivariant.cli"]
#: The repository
ROOT = Path(__file__).resolve().parent.parent


def cli(*args: str, cwd: Path, timeout: float = 300, **kwargs) -> subprocess.CompletedProcess:
    """``sb3-equivariant ARGS`` run to its end in ``cwd``, output captured as text."""
    return subprocess.run([*CLI, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout, **kwargs)


def one_line_exit_2(done: subprocess.CompletedProcess) -> bool:
    """Whether a command ended as a user error should: exit code 2, one line on stderr, no traceback."""
    return done.returncode == 2 and done.stderr.count("\n") == 1 and "Traceback" not in done.stderr


def zoo_train(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """rl_zoo3's train with the package's YAML keys (``sb3-equivariant train``'s module), one thread, seed 0."""
    command = [sys.executable, "-m", "sb3_equivariant.experiments.zoo_train", "--gym-packages", "sb3_equivariant",
               "--num-threads", "1", "--seed", "0", *args]  # fmt: skip
    return subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=600)


def records(out: Path) -> dict[str, dict]:
    """The run records of a comparison folder, by ``ARM/seedN``."""
    return {str(p.parent.relative_to(out / "runs")): json.loads(p.read_text()) for p in (out / "runs").glob("*/*/result.json")}


def children(pid: int) -> list[int]:
    """The PIDs whose parent is ``pid`` (from /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def alive(pid: int) -> bool:
    """Whether a process exists and is not a zombie."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


def mounted(tmp_path: Path, script: str) -> subprocess.CompletedProcess:
    """``script`` (sh) in a user and mount namespace of its own, with a 1 MiB tmpfs on ``tmp_path/disk``."""
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-rm", "true"], capture_output=True).returncode:
        pytest.skip("needs unshare with user namespaces to mount a small file system")
    (tmp_path / "disk").mkdir()
    setup = f"mount -t tmpfs -o size=1m tmpfs {tmp_path / 'disk'} && "
    return subprocess.run(["unshare", "-rm", "sh", "-c", setup + script], cwd=tmp_path, capture_output=True, text=True)

"""
Where runs execute: a ``Backend`` starts a ``Job`` per run whose files end up in the run's folder, and stops its own
jobs; ``ProcessBackend`` runs each as a local child process in its own process group.
"""

from __future__ import annotations

import abc
import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import time
from typing import IO, TypeVar

from sb3_equivariant.experiments.runs import Run, RunKind

#: Seconds between a child's SIGTERM and its SIGKILL when the runner stops
GRACE = 10.0


def _die_with_parent() -> None:
    """In the child, before exec: receive SIGTERM if the runner dies (even by SIGKILL), so no run trains orphaned."""
    with contextlib.suppress(Exception):
        ctypes.CDLL(None).prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG


#: A run is one core's work (``jobs`` runs at a time), so its numerical libraries get one thread each: threaded BLAS
#: on cores other runs keep busy is several times slower, even for the small matrices of a group's transforms
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def start_process(command: list[str], log: IO) -> subprocess.Popen:
    """
    A run's command as a child in a process group of its own, with ``ONE_THREAD``, output to ``log``, ended when its
    parent dies.
    """
    return subprocess.Popen(
        command,
        stdout=log,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        start_new_session=True,
        env={**os.environ, **ONE_THREAD},
        preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
    )


class Job(abc.ABC):
    """
    A run in flight on a backend.

    :param run: The run
    """

    #: What progress lines say of the run while its progress is not known
    waiting = "starting"

    def __init__(self, run: Run) -> None:
        self.run, self.start = run, time.monotonic()
        #: Why the run failed other than by its exit code, once ``poll`` has returned
        self.failure: str | None = None

    @abc.abstractmethod
    def poll(self) -> int | None:
        """The run's exit code once it ended and its files are in ``run.dir``, else ``None``."""

    def progress(self, kind: RunKind) -> int | None:
        """How far the run is, in ``kind.unit``."""
        return kind.progress(self.run)


class Backend(abc.ABC):
    """
    Where runs execute, in a ``with`` block: ``start`` gives a ``Job`` whose files end up in its run's folder; ``stop``
    ends jobs it started.
    """

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc) -> None:
        return None

    @abc.abstractmethod
    def start(self, run: Run, kind: RunKind) -> Job:
        """Start a run (its folder exists, without what an earlier attempt wrote)."""

    @abc.abstractmethod
    def stop(self, jobs: list[Job]) -> None:
        """End ``jobs`` (nothing of them is recorded), waiting until they have."""


J = TypeVar("J", bound=Job)


def own_jobs(jobs: list[Job], job_type: type[J]) -> list[J]:
    """The jobs as the backend's own type of job; ``TypeError`` for a job another backend started."""
    own = [job for job in jobs if isinstance(job, job_type)]
    if len(own) != len(jobs):
        foreign = ", ".join(job.run.name for job in jobs if not isinstance(job, job_type))
        raise TypeError(f"only {job_type.__name__} jobs can be stopped by this backend, not those of {foreign}")
    return own


class _Process(Job):
    """A run as a local child process."""

    def __init__(self, run: Run, command: list[str]) -> None:
        super().__init__(run)
        self.log = (run.dir / "log.txt").open("w")
        self.process = start_process(command, self.log)

    def poll(self) -> int | None:
        code = self.process.poll()
        if code is not None:
            self.log.close()
        return code

    def signal(self, signum: int) -> None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.process.pid, signum)


class ProcessBackend(Backend):
    """Runs as child processes of this one, each in its own process group (the default)."""

    def start(self, run: Run, kind: RunKind) -> Job:
        return _Process(run, kind.command(run))

    def stop(self, jobs: list[Job]) -> None:
        """SIGTERM every child's process group, SIGKILL those still alive after ``GRACE`` s."""
        processes = own_jobs(jobs, _Process)
        for job in processes:
            job.signal(signal.SIGTERM)
        deadline = time.monotonic() + GRACE
        for job in processes:
            try:
                job.process.wait(timeout=max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                job.signal(signal.SIGKILL)
                job.process.wait()
            job.signal(signal.SIGKILL)  # anything the child left in its group
            job.log.close()

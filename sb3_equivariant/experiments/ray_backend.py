"""
The Ray backend of the runner: each run is one Ray task (one CPU) that executes the run's command, built for a
temporary folder of its own on whichever machine Ray picks, and returns the run's files (trained models only on
request); the driver writes them into the run's folder, where the runner checks them as it checks a local run's.
Workers need the package installed and the comparison's input files (YAML file, datasets) at the same paths, but no
shared file system.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import os
import re
import shutil
import signal
import socket
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from sb3_equivariant.errors import UserError, interrupt_in
from sb3_equivariant.experiments.backends import GRACE, Backend, Job, own_jobs, start_process
from sb3_equivariant.experiments.runs import Run, RunKind
from sb3_equivariant.extras import require_extras

#: Times Ray runs a task again when its worker dies (a run that fails on its own is not run again)
RETRIES = 3
#: Object store of a local instance (the files of a run are kilobytes to megabytes)
LOCAL_OBJECT_STORE = 200 * 1024**2
#: Where tasks make their temporary folders, under the worker's temporary directory
SCRATCH = "sb3-equivariant-ray"
#: Seconds to wait for a head node to accept a connection
CONNECT_TIMEOUT = 5.0
_HOST_PORT = re.compile(r"(ray://)?[A-Za-z0-9.\-]+:\d{1,5}")


def check_address(address: str) -> str:
    """
    A ``--ray`` address: ``auto`` (the cluster this machine belongs to, or ``RAY_ADDRESS``), ``local`` (a new
    instance on 127.0.0.1 with this machine's CPUs), ``HOST:PORT`` of a head node, or a ``ray://HOST:PORT`` client URL.

    :raises UserError: for anything else
    """
    if address in ("auto", "local") or _HOST_PORT.fullmatch(address):
        return address
    raise UserError(f"--ray takes auto, local, HOST:PORT or ray://HOST:PORT, not {address!r}")


def check_reachable(address: str, timeout: float = CONNECT_TIMEOUT) -> None:
    """
    ``UserError`` if nothing accepts a connection at a ``HOST:PORT`` or ``ray://HOST:PORT`` address (``ray.init``
    would retry for minutes).
    """
    host, _, port = address.removeprefix("ray://").rpartition(":")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as error:
        raise UserError(f"cannot connect to Ray at {address}: {error.strerror or error}") from None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def scratch_folder() -> Path:
    """
    A new temporary folder for one task, named after the worker's PID; first, those of workers that died (whose task
    could not clean up) are removed.
    """
    base = Path(tempfile.gettempdir()) / SCRATCH
    base.mkdir(exist_ok=True)
    for old in base.iterdir():
        pid = old.name.partition("-")[0]
        if pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(old, ignore_errors=True)
    return Path(tempfile.mkdtemp(prefix=f"{os.getpid()}-", dir=base))


def run_files(folder: Path, models: tuple[str, ...], keep_models: bool) -> dict[str, bytes]:
    """
    The files of a run's folder by relative path, without those matching ``models`` unless ``keep_models``.

    :param folder: The run's folder
    :param models: Glob patterns of the trained models
    :param keep_models: Keep them too
    """
    left = set() if keep_models else {path for pattern in models for path in folder.glob(pattern)}
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file() and p not in left}


def execute(command: Callable[[Run], list[str]], arm: str, seed: int, models: tuple[str, ...], keep_models: bool) -> dict:
    """
    The body of a run's task: the run's command built for a run in a temporary folder, executed there as a child in
    its own process group (ended if the worker dies), and the folder's files.

    :return: ``returncode``, ``files`` (relative path to content), ``node`` and ``seconds`` (of the command)
    """
    scratch = scratch_folder()
    try:
        run = Run(arm, seed, scratch)
        run.dir.mkdir(parents=True)
        start = time.monotonic()
        with (run.dir / "log.txt").open("w") as log:
            code = start_process(command(run), log).wait()
        seconds = time.monotonic() - start
        return {
            "returncode": code,
            "files": run_files(run.dir, models, keep_models),
            "node": socket.gethostname(),
            "seconds": seconds,
        }
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


@contextlib.contextmanager
def interrupts_surface() -> Iterator[None]:
    """
    Within the block, an interrupt that arrived inside one of Ray's extension functions (and came out of it as a
    ``SystemError``) is raised as the ``Interrupted`` it is.
    """
    try:
        yield
    except SystemError as error:
        interrupt = interrupt_in(error)
        if interrupt is None:
            raise
        raise interrupt from None


def import_ray():
    """The ``ray`` module; ``MissingExtra`` naming the extra if it is not installed."""
    require_extras("--ray", "ray")
    return importlib.import_module("ray")


class _Task(Job):
    """A run as a Ray task."""

    waiting = "running on Ray"

    def __init__(self, run: Run, backend: RayBackend, kind: RunKind) -> None:
        super().__init__(run)
        self.ray = backend.ray
        self.ref = backend.task().remote(kind.command, run.arm, run.seed, kind.models, backend.keep_models)
        #: What the task shipped back once it ended: ``run``, ``node``, ``bytes``, ``command_seconds``, ``seconds``
        self.shipment: dict | None = None

    def poll(self) -> int | None:
        ray = self.ray
        with interrupts_surface():
            ready, _ = ray.wait([self.ref], timeout=0)
            if not ready:
                return None
            try:
                outcome = ray.get(self.ref)
            except ray.exceptions.RayError as error:  # not the run's own failure: its worker died more than RETRIES times
                self.failure = f"Ray task failed: {type(error).__name__}: {' '.join(str(error).split())[:300]}"
                return -1
        shipped = 0
        for name, content in outcome["files"].items():
            path = self.run.dir / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(content)
            shipped += len(content)
        seconds = time.monotonic() - self.start
        self.shipment = {
            "run": self.run.name,
            "node": outcome["node"],
            "bytes": shipped,
            "command_seconds": outcome["seconds"],
            "seconds": seconds,
        }
        return outcome["returncode"]

    def progress(self, kind: RunKind) -> int | None:
        return None  # the run's files are on its worker until it ends


class RayBackend(Backend):
    """
    Runs as Ray tasks of one CPU each; in a ``with`` block, connected to the cluster (or a local instance it starts
    and shuts down).

    :param address: See ``check_address``
    :param keep_models: Ship the trained models back too (``RunKind.models``)
    :param cpus: CPUs of a local instance (default: this machine's)
    """

    def __init__(self, address: str, keep_models: bool = False, cpus: int | None = None) -> None:
        self.address, self.keep_models, self.cpus = check_address(address), keep_models, cpus
        self.ray = import_ray()
        self.remote = None  # the Ray task function, once connected (in the with block)
        self.tasks: list[_Task] = []  # every task started, in order

    def __enter__(self) -> RayBackend:
        ray = self.ray
        main = threading.current_thread() is threading.main_thread()
        handler = signal.getsignal(signal.SIGTERM) if main else None
        if self.address == "local":
            options = dict(
                address="local",
                _node_ip_address="127.0.0.1",
                include_dashboard=False,
                num_cpus=self.cpus,
                object_store_memory=LOCAL_OBJECT_STORE,
            )
        else:
            if self.address != "auto":
                check_reachable(self.address)
            options = dict(address=self.address)
        if not self.address.startswith("ray://"):
            options["log_to_driver"] = False  # a run's output goes to its log.txt
        try:
            ray.init(logging_level=logging.ERROR, **options)
        except (ConnectionError, TimeoutError, RuntimeError, ValueError) as error:
            raise UserError(f"cannot connect to Ray at {self.address}: {' '.join(str(error).split())[:300]}") from None
        except BaseException as error:  # an interrupt during start-up: what Ray started so far goes too
            interrupt = interrupt_in(error)
            with contextlib.suppress(Exception):
                ray.shutdown()
            if interrupt is not None:
                raise interrupt from None
            raise
        finally:
            if main:
                signal.signal(signal.SIGTERM, handler)  # ray.init sets its own, which exits at once
        self.remote = ray.remote(num_cpus=1, max_retries=RETRIES, retry_exceptions=False)(execute)
        self.tasks = []
        return self

    def __exit__(self, *exc) -> None:
        self.ray.shutdown()

    def task(self):
        """The Ray task function that executes a run; ``RuntimeError`` outside the ``with`` block."""
        if self.remote is None:
            raise RuntimeError("RayBackend starts runs only inside its with block (connected to Ray)")
        return self.remote

    def start(self, run: Run, kind: RunKind) -> Job:
        self.tasks.append(_Task(run, self, kind))
        return self.tasks[-1]

    def stop(self, jobs: list[Job]) -> None:
        """Cancel every task, killing its worker (and with it the run's process), and wait until Ray reports them ended."""
        refs = [job.ref for job in own_jobs(jobs, _Task)]
        for ref in refs:
            with contextlib.suppress(Exception):
                self.ray.cancel(ref, force=True)
        with contextlib.suppress(Exception):
            self.ray.wait(refs, num_returns=len(refs), timeout=GRACE)

"""
The runner of ``compare``, ``generalize`` and ``dt-compare``: each (arm, seed) run is one process trained into a
folder of its own (a local child in its own process group by default, or a Ray task: ``ray_backend``), and recorded
in ``result.json`` only when its output proves it complete, whatever the backend. The output folder holds the
comparison's settings and is locked by one process at a time; SIGINT and SIGTERM stop every run and record nothing
partial.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from sb3_equivariant.errors import IncompleteResults, Interrupted, UserError, interrupt_in
from sb3_equivariant.files import FolderBusyError, FolderLock, atomic_write

SETTINGS = "settings.json"
#: Seconds between a child's SIGTERM and its SIGKILL when the runner stops
GRACE = 10.0


def plural(n: int, word: str) -> str:
    """``1 seed``, ``2 seeds``."""
    return f"{n} {word}{'' if n == 1 else 's'}"


@dataclass(frozen=True)
class Run:
    """One (arm, seed) run of a comparison and where its files go."""

    arm: str
    seed: int
    root: Path

    @property
    def dir(self) -> Path:
        return self.root / "runs" / self.arm.replace("/", "-") / f"seed{self.seed}"

    @property
    def record(self) -> Path:
        """``result.json``: the run's result, with ``"status": "finished"`` once the runner has checked it."""
        return self.dir / "result.json"

    @property
    def name(self) -> str:
        return f"{self.arm} seed {self.seed}"


@dataclass(frozen=True)
class RunSpec:
    """
    What the runner needs to know of a kind of run.

    :param command: The command line of a run, built for the folder of the run it is given (a remote backend gives it
        a run in a temporary folder of its own)
    :param read: The result of a run whose process exited 0 (``arm``, ``seed``, ``eval_timesteps``, ``eval_returns``,
        ...); may raise
    :param incomplete: Why a result does not prove a complete run (budget not reached, evaluations missing), or ``None``
    :param progress: How far an in-flight run is, in ``unit`` (``None`` if not known yet)
    :param budget: Each run's budget, in ``unit``
    :param unit: What the budget counts
    :param models: Glob patterns (in the run's folder) of the trained models that ``read`` does not need: a remote
        backend ships them back only when asked to
    """

    command: Callable[[Run], list[str]]
    read: Callable[[Run], dict]
    incomplete: Callable[[dict], str | None]
    progress: Callable[[Run], int | None]
    budget: int
    unit: str = "timesteps"
    models: tuple[str, ...] = ()


def _numbers(value: object) -> bool:
    return isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)


def record_problem(run: Run, record: object) -> str | None:
    """
    Why a run's record cannot be counted as this run's result: not a finished record, not of this run (a folder copied
    into another arm's or seed's place), or damaged (keys missing, wrong types). ``None`` when it can.

    :param run: The run the record was found for
    :param record: The parsed ``result.json``
    """
    if not isinstance(record, dict) or record.get("status") != "finished":
        return "not a finished run's record"
    if record.get("arm") != run.arm or record.get("seed") != run.seed:
        return f"the record is of {record.get('arm')} seed {record.get('seed')}, not of {run.name}"
    timesteps, returns = record.get("eval_timesteps"), record.get("eval_returns")
    if not (_numbers(timesteps) and _numbers(returns) and len(timesteps) == len(returns) and timesteps):
        return "its evaluations are missing or damaged"
    logs = [record.get(key, {}) for key in ("episodes", "equivariance")]
    if not all(isinstance(log, dict) and all(_numbers(v) for v in log.values()) for log in logs):
        return "its logs are damaged"
    if not isinstance(record.get("wall_time", 0.0), (int, float)):
        return "its wall time is damaged"
    return None


def finished_result(run: Run, spec: RunSpec) -> dict | None:
    """
    The run's record if it is this run's, says the run finished and its content proves it, else ``None`` (the run is
    to be made again; a record found but not counted is said so on stdout).
    """
    try:
        record = json.loads(run.record.read_text())
    except FileNotFoundError:
        return None
    except (json.JSONDecodeError, UnicodeDecodeError):
        print(f"{run.name}: {run.record} is not JSON: running it again", flush=True)
        return None
    problem = record_problem(run, record)
    if problem is None:
        try:
            problem = spec.incomplete(record)
        except (KeyError, TypeError, ValueError) as error:
            problem = f"damaged record ({type(error).__name__}: {error})"
    if problem is not None:
        if isinstance(record, dict) and record.get("status") == "finished":
            print(f"{run.name}: {run.record} is not counted ({problem}): running it again", flush=True)
        return None
    return record


def check_outcome(results: list[dict], failures: list[str], arms: list[str], out: Path) -> None:
    """``IncompleteResults`` if a run failed or an arm has no finished run (the summary is written by then)."""
    missing = [arm for arm in arms if not any(r["arm"] == arm for r in results)]
    if failures or missing:
        what = [plural(len(failures), "run") + " failed"] if failures else []
        what += [f"no finished run of {', '.join(missing)}"] if missing else []
        raise IncompleteResults(
            f"{' and '.join(what)} (listed in {Path(out) / 'summary.md'}); fix the cause and re-run the same command, "
            "which keeps the finished runs"
        )


# ------------------------------------------------------------------------------------------------ the output folder
def _json(value):
    return json.loads(json.dumps(value))


def setting_differences(stored: dict, current: dict) -> list[str]:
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


def read_settings(out: Path) -> dict | None:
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
    return stored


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
def output_folder(out: Path, settings: dict, overwrite: bool = False) -> Iterator[Path]:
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


# ------------------------------------------------------------------------------------------------ backends
def _die_with_parent() -> None:
    """In the child, before exec: receive SIGTERM if the runner dies (even by SIGKILL), so no run trains orphaned."""
    with contextlib.suppress(Exception):
        ctypes.CDLL(None).prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG


def _last_line(path: Path) -> str:
    with contextlib.suppress(OSError):
        lines = [line.strip() for line in path.read_text(errors="replace").splitlines() if line.strip()]
        if lines:
            return lines[-1][:300]
    return ""


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def fresh_folder(run: Run) -> None:
    """Empty the run's folder: whatever an earlier attempt left is never read."""
    shutil.rmtree(run.dir, ignore_errors=True)
    run.dir.mkdir(parents=True)


#: A run is one core's work (``jobs`` runs at a time), so its numerical libraries get one thread each: threaded BLAS
#: on cores other runs keep busy is several times slower, even for the small matrices of a group's transforms
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def start_process(command: list[str], log: IO) -> subprocess.Popen:
    """
    A run's command as a child in a process group of its own, with ``ONE_THREAD``, output to ``log``, ended when its
    parent dies.
    """
    popen = {"preexec_fn": _die_with_parent} if sys.platform.startswith("linux") else {}
    return subprocess.Popen(
        command,
        stdout=log,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        start_new_session=True,
        env={**os.environ, **ONE_THREAD},
        **popen,
    )


class Job:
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

    def poll(self) -> int | None:
        """The run's exit code once it ended and its files are in ``run.dir``, else ``None``."""
        raise NotImplementedError

    def progress(self, spec: RunSpec) -> int | None:
        """How far the run is, in ``spec.unit``."""
        return spec.progress(self.run)


class Backend:
    """Where runs execute: ``start`` gives a ``Job`` whose files end up in its run's folder; ``stop`` ends jobs."""

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc) -> None:
        return None

    def start(self, run: Run, spec: RunSpec) -> Job:
        raise NotImplementedError

    def stop(self, jobs: list[Job]) -> None:
        """End ``jobs`` (nothing of them is recorded), waiting until they have."""
        raise NotImplementedError


class _Process(Job):
    """A run as a local child process."""

    def __init__(self, run: Run, command: list[str]) -> None:
        super().__init__(run)
        fresh_folder(run)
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

    def start(self, run: Run, spec: RunSpec) -> Job:
        return _Process(run, spec.command(run))

    def stop(self, jobs: list[Job]) -> None:
        """SIGTERM every child's process group, SIGKILL those still alive after ``GRACE`` s."""
        for job in jobs:
            job.signal(signal.SIGTERM)
        deadline = time.monotonic() + GRACE
        for job in jobs:
            try:
                job.process.wait(timeout=max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                job.signal(signal.SIGKILL)
                job.process.wait()
            job.signal(signal.SIGKILL)  # anything the child left in its group
            job.log.close()


class Runner:
    """
    Execute runs, ``jobs`` at a time, skipping finished ones.

    :param spec: The kind of run
    :param jobs: Runs at a time
    :param progress_every: Seconds between progress lines
    :param backend: Where the runs execute (default: local child processes)
    """

    def __init__(self, spec: RunSpec, jobs: int, progress_every: float = 30.0, backend: Backend | None = None) -> None:
        self.spec, self.jobs, self.progress_every = spec, jobs, progress_every
        self.backend = backend if backend is not None else ProcessBackend()
        self.active: list[Job] = []
        self.wall_times: list[float] = []

    def run_all(self, runs: list[Run]) -> tuple[list[dict], list[str]]:
        """
        Run what is not finished; returns the finished runs' results (in the order of ``runs``) and the failures. On
        SIGINT or SIGTERM (``Interrupted``), every child is stopped, nothing partial is recorded, and the interrupt
        propagates.
        """
        results: dict[Run, dict] = {}
        for run in runs:
            result = finished_result(run, self.spec)
            if result is not None:
                results[run] = result
        todo = deque(run for run in runs if run not in results)
        print(
            f"{plural(len(runs), 'run')}: {len(results)} already finished, {len(todo)} to go, {self.jobs} at a time",
            flush=True,
        )
        failures: list[str] = []
        try:
            self._loop(todo, results, failures, len(runs))
        except BaseException as error:  # an interrupt, or anything else: no child goes on without its runner
            stopped = self.stop()
            interrupt = interrupt_in(error)
            if interrupt is None:
                raise
            print(
                f"interrupted ({signal.Signals(interrupt.signum).name}): {len(results)} of {plural(len(runs), 'run')} "
                f"finished; {plural(stopped, 'run')} stopped and not recorded. Re-run the same command to resume.",
                file=sys.stderr,
                flush=True,
            )
            if isinstance(error, (Interrupted, KeyboardInterrupt)):
                raise
            raise interrupt from None  # an interrupt that came out of an extension function as another error
        return [results[run] for run in runs if run in results], failures

    def _loop(self, todo: deque, results: dict, failures: list[str], total: int) -> None:
        last_progress = time.monotonic()
        while todo or self.active:
            while todo and len(self.active) < self.jobs:
                run = todo.popleft()
                self.active.append(self.backend.start(run, self.spec))
                print(f"start {run.name} ({len(results) + len(failures) + len(self.active)}/{total})", flush=True)
            ended = [(a, code) for a in self.active if (code := a.poll()) is not None]
            for active, code in ended:
                self.active.remove(active)
                done = len(results) + len(failures) + 1
                try:
                    result = self._record(active, code)
                except RuntimeError as error:
                    failures.append(f"{active.run.name}: {error}")
                    print(f"[{done}/{total}] {active.run.name} FAILED: {error}", flush=True)
                    continue
                results[active.run] = result
                print(
                    f"[{done}/{total}] {active.run.name}: final evaluation {result['eval_returns'][-1]:.1f} "
                    f"({_duration(result['wall_time'])}){self._eta(len(todo))}",
                    flush=True,
                )
            if self.active and time.monotonic() - last_progress >= self.progress_every:
                last_progress = time.monotonic()
                flight = ", ".join(self._where(a) for a in self.active)
                print(f"in flight: {flight}; {len(results)}/{total} finished{self._eta(len(todo))}", flush=True)
            time.sleep(0.1)

    def _record(self, active: Job, code: int) -> dict:
        """
        Check the output of an ended run (whatever its backend) and write its record; ``RuntimeError`` if it failed or
        is incomplete.
        """
        run, log = active.run, active.run.dir / "log.txt"
        if active.failure is not None:
            raise RuntimeError(f"{active.failure} (log: {log})" if log.exists() else active.failure)
        if code != 0:
            last = _last_line(log)
            raise RuntimeError(f"exit code {code}{': ' + last if last else ''} (log: {log})")
        try:
            result = self.spec.read(run)
        except Exception as error:
            raise RuntimeError(f"{error} (log: {log})") from error
        why = self.spec.incomplete(result)
        if why is not None:
            raise RuntimeError(f"incomplete, not recorded: {why} (log: {log})")
        wall_time = time.monotonic() - active.start
        self.wall_times.append(wall_time)
        record = {**result, "status": "finished", "wall_time": wall_time}
        atomic_write(run.record, json.dumps(record))
        return record

    def _fraction(self, active: Job) -> float | None:
        with contextlib.suppress(Exception):
            done = active.progress(self.spec)
            if done is not None:
                return min(max(done / self.spec.budget, 0.0), 1.0)
        return None

    def _where(self, active: Job) -> str:
        fraction = self._fraction(active)
        if fraction is None:
            return f"{active.run.name} {active.waiting}"
        return f"{active.run.name} at {round(fraction * self.spec.budget):,}/{self.spec.budget:,} {self.spec.unit}"

    def _eta(self, queued: int) -> str:
        """``; ~N s to go``: the work left (queued runs and the rest of those in flight) shared among ``jobs``."""
        if not queued and not self.active:
            return ""
        fractions = {id(a): self._fraction(a) for a in self.active}
        if self.wall_times:
            per_run = sum(self.wall_times) / len(self.wall_times)
        else:  # from the runs in flight: elapsed time over the fraction done
            rates = [(time.monotonic() - a.start) / f for a in self.active if (f := fractions[id(a)]) and f > 0.05]
            if not rates:
                return ""
            per_run = sum(rates) / len(rates)
        rest = [1.0 - (fractions[id(a)] or 0.0) for a in self.active]
        work = per_run * (queued + sum(rest))
        seconds = max(work / self.jobs, per_run * max(rest, default=0.0))
        return f"; ~{_duration(seconds)} to go" if math.isfinite(seconds) else ""

    def stop(self) -> int:
        """End every run in flight through the backend, signals ignored meanwhile; returns how many."""
        stopped = len(self.active)
        main = threading.current_thread() is threading.main_thread()  # only there can handlers be set
        ignored = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)} if main else {}
        try:
            self.backend.stop(self.active)
        finally:
            self.active = []
            for s, handler in ignored.items():
                signal.signal(s, handler)
        return stopped

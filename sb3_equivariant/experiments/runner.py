"""
The runner of ``compare``, ``generalize`` and ``dt-compare``: it executes (arm, seed) runs on a backend
(``backends``: local child processes, or Ray tasks in ``ray_backend``), ``jobs`` at a time, counts a run only when
its record proves it complete (``runs``), and says how far it is. The output folder and its settings are kept by
``folder``; SIGINT and SIGTERM stop every run and record nothing partial.
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import sys
import threading
import time
from collections import deque
from pathlib import Path

from sb3_equivariant.errors import Interrupted, interrupt_in
from sb3_equivariant.experiments.backends import Backend, Job, ProcessBackend
from sb3_equivariant.experiments.folder import ResultsFolder
from sb3_equivariant.experiments.records import FinishedRun
from sb3_equivariant.experiments.runs import Run, RunKind, finished_result, plural
from sb3_equivariant.files import atomic_write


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


class Runner:
    """
    Execute runs, ``jobs`` at a time, skipping finished ones.

    :param kind: The kind of run
    :param jobs: Runs at a time
    :param folder: The results folder the runs are in (``folder.output_folder``): what they must have been made with,
        and its manifest, which lists what each run writes
    :param progress_every: Seconds between progress lines
    :param backend: Where the runs execute (default: local child processes)
    """

    def __init__(
        self, kind: RunKind, jobs: int, folder: ResultsFolder, progress_every: float = 30.0, backend: Backend | None = None
    ) -> None:
        self.kind, self.jobs, self.folder, self.progress_every = kind, jobs, folder, progress_every
        self.backend = backend if backend is not None else ProcessBackend()
        self.active: list[Job] = []
        self.wall_times: list[float] = []

    def run_all(self, runs: list[Run]) -> tuple[list[FinishedRun], list[str]]:
        """
        Run what is not finished; returns the finished runs' results (in the order of ``runs``) and the failures. On
        SIGINT or SIGTERM (``Interrupted``), every child is stopped, nothing partial is recorded, and the interrupt
        propagates.
        """
        results: dict[Run, FinishedRun] = {}
        for run in runs:
            if run.root != self.folder.path:
                raise ValueError(f"{run.name} is not a run of {self.folder.path}")
            result = finished_result(run, self.kind, self.folder.made_with(run.arm))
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

    def _loop(self, todo: deque[Run], results: dict[Run, FinishedRun], failures: list[str], total: int) -> None:
        last_progress = time.monotonic()
        while todo or self.active:
            while todo and len(self.active) < self.jobs:
                run = todo.popleft()
                self.folder.begin_run(run.dir)
                self.active.append(self.backend.start(run, self.kind))
                print(f"start {run.name} ({len(results) + len(failures) + len(self.active)}/{total})", flush=True)
            ended = [(a, code) for a in self.active if (code := a.poll()) is not None]
            for active, code in ended:
                self.active.remove(active)
                self.folder.end_run(active.run.dir)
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

    def _record(self, active: Job, code: int) -> FinishedRun:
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
            result = self.kind.read(run)
        except Exception as error:
            raise RuntimeError(f"{error} (log: {log})") from error
        why = self.kind.incomplete(result)
        if why is not None:
            raise RuntimeError(f"incomplete, not recorded: {why} (log: {log})")
        wall_time = time.monotonic() - active.start
        self.wall_times.append(wall_time)
        record: FinishedRun = {
            **result,
            "status": "finished",
            "wall_time": wall_time,
            "made_with": self.folder.made_with(run.arm),
        }
        self.folder.manifest.add(run.record)
        atomic_write(run.record, json.dumps(record))
        return record

    def _fraction(self, active: Job) -> float | None:
        with contextlib.suppress(Exception):
            done = active.progress(self.kind)
            if done is not None:
                return min(max(done / self.kind.budget, 0.0), 1.0)
        return None

    def _where(self, active: Job) -> str:
        fraction = self._fraction(active)
        if fraction is None:
            return f"{active.run.name} {active.waiting}"
        return f"{active.run.name} at {round(fraction * self.kind.budget):,}/{self.kind.budget:,} {self.kind.unit}"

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
            for job in self.active:
                self.folder.end_run(job.run.dir)
            self.active = []
            for s, handler in ignored.items():
                signal.signal(s, handler)
        return stopped

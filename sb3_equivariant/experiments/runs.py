"""One run of a comparison: where its files go, what kind of run it is (``RunKind``), and when its record counts."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TypeGuard

from sb3_equivariant.errors import IncompleteResults
from sb3_equivariant.experiments.records import FinishedRun, RunResult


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
class RunKind:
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
    read: Callable[[Run], RunResult]
    incomplete: Callable[[RunResult], str | None]
    progress: Callable[[Run], int | None]
    budget: int
    unit: str = "timesteps"
    models: tuple[str, ...] = ()


def _numbers(value: object) -> TypeGuard[list[int | float]]:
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
    if isinstance(record.get("wall_time"), bool) or not isinstance(record.get("wall_time"), (int, float)):
        return "its wall time is missing or damaged"
    return None


def finished_result(run: Run, kind: RunKind) -> FinishedRun | None:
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
            problem = kind.incomplete(record)
        except (KeyError, TypeError, ValueError) as error:
            problem = f"damaged record ({type(error).__name__}: {error})"
    if problem is not None:
        if isinstance(record, dict) and record.get("status") == "finished":
            print(f"{run.name}: {run.record} is not counted ({problem}): running it again", flush=True)
        return None
    return record


def check_outcome(results: list[FinishedRun], failures: list[str], arms: list[str], out: Path) -> None:
    """``IncompleteResults`` if a run failed or an arm has no finished run (the summary is written by then)."""
    missing = [arm for arm in arms if not any(r["arm"] == arm for r in results)]
    if failures or missing:
        what = [plural(len(failures), "run") + " failed"] if failures else []
        what += [f"no finished run of {', '.join(missing)}"] if missing else []
        raise IncompleteResults(
            f"{' and '.join(what)} (listed in {Path(out) / 'summary.md'}); fix the cause and re-run the same command, "
            "which keeps the finished runs"
        )

"""One run of a comparison: where its files go, what kind of run it is (``RunKind``), and when its record counts."""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeGuard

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


#: The settings that say what budget and evaluations a run had, named when a record's differ
BUDGET = ("timesteps", "steps", "eval_freq", "eval_episodes")


def made_with(settings: Mapping[str, Any], arm: str) -> dict[str, Any]:
    """
    What a run of ``arm`` is made with, as its record keeps it: the budget and evaluation settings, and a digest of
    everything the run depends on (the folder's shared settings and the arm's own).
    """
    shared = {key: value for key, value in settings.items() if key != "arms"}
    everything = json.dumps({**shared, "arm": settings["arms"].get(arm)}, sort_keys=True)
    return {**{key: shared[key] for key in BUDGET if key in shared}, "digest": hashlib.sha256(everything.encode()).hexdigest()}


def made_with_problem(record: Mapping[str, Any], expected: Mapping[str, Any]) -> str | None:
    """Why a record was not made with ``expected`` (``made_with``), or ``None``."""
    found = record.get("made_with")
    if not isinstance(found, dict):
        return "it does not say what it was made with (an earlier version's record)"
    changed = [
        f"{key} {found.get(key)!r}, now {value!r}"
        for key, value in expected.items()
        if key != "digest" and found.get(key) != value
    ]
    if changed:
        return f"it was made with {', '.join(changed)}"
    return None if found.get("digest") == expected["digest"] else "it was made with other settings"


def _numbers(value: object) -> TypeGuard[list[int | float]]:
    """A list of finite numbers (no booleans, NaN or infinities)."""
    return isinstance(value, list) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value
    )


def _log_problem(name: str, log: object) -> str | None:
    """Why a record's log (columns of numbers) is damaged, or ``None``."""
    if not isinstance(log, dict):
        return f"its {name} log is not a table"
    if not all(_numbers(v) for v in log.values()):
        return f"its {name} log holds values that are not finite numbers"
    if len({len(v) for v in log.values()}) > 1:
        return f"its {name} log has columns of different lengths"
    return None


def _non_finite(value: object) -> str | None:
    """The path of the first number in ``value`` (a parsed JSON record) that is not finite, or ``None``."""
    if isinstance(value, float) and not math.isfinite(value):
        return ""
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, item in items:
        inner = _non_finite(item)
        if inner is not None:
            return f"{key}{'.' + inner if inner else ''}"
    return None


def record_problem(run: Run, record: object, made_with: Mapping[str, Any]) -> str | None:
    """
    Why a run's record cannot be counted as this run's result: not a finished record, not of this run (a folder copied
    into another arm's or seed's place), made with other settings (another budget, evaluations or hyperparameters), or
    damaged (keys missing, wrong types, numbers that are not finite, columns of different lengths). ``None`` when it can.

    :param run: The run the record was found for
    :param record: The parsed ``result.json``
    :param made_with: What the run must have been made with (``folder.made_with``)
    """
    if not isinstance(record, dict) or record.get("status") != "finished":
        return "not a finished run's record"
    if record.get("arm") != run.arm or record.get("seed") != run.seed:
        return f"the record is of {record.get('arm')} seed {record.get('seed')}, not of {run.name}"
    problem = made_with_problem(record, made_with)
    if problem is not None:
        return problem
    bad = _non_finite(record)
    if bad is not None:
        return f"its {bad} is not a finite number"
    timesteps, returns = record.get("eval_timesteps"), record.get("eval_returns")
    if not (_numbers(timesteps) and _numbers(returns) and len(timesteps) == len(returns) and timesteps):
        return "its evaluations are missing or damaged"
    for key in ("episodes", "equivariance"):
        problem = _log_problem(key, record.get(key, {}))
        if problem is not None:
            return problem
    if not _numbers([record.get("wall_time")]):
        return "its wall time is missing or damaged"
    return None


def finished_result(run: Run, kind: RunKind, made_with: Mapping[str, Any]) -> FinishedRun | None:
    """
    The run's record if it is this run's, was made with ``made_with``, says the run finished and its content proves it,
    else ``None`` (the run is to be made again; a record found but not counted is said so on stdout, with why).
    """
    try:
        record = json.loads(run.record.read_text())
    except FileNotFoundError:
        return None
    except (ValueError, OSError) as error:
        print(f"{run.name}: {run.record} cannot be read ({type(error).__name__}): running it again", flush=True)
        return None
    problem = record_problem(run, record, made_with)
    if problem is None:
        try:
            problem = kind.incomplete(record)
        except (KeyError, TypeError, ValueError, OverflowError, IndexError) as error:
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

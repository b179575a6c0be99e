"""``dt-compare``: standard vs equivariant Decision Transformer over seeds, through the runner and report of ``compare``."""

from __future__ import annotations

import hashlib
import json
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

import sb3_equivariant
from sb3_equivariant.errors import UserError, require_non_negative, require_positive
from sb3_equivariant.experiments.backends import Backend
from sb3_equivariant.experiments.pipeline import run_comparison
from sb3_equivariant.experiments.records import FinishedRun, RunResult, Settings
from sb3_equivariant.experiments.report import aggregate
from sb3_equivariant.experiments.runs import Run, RunKind, plural
from sb3_equivariant.offline.config import MODELS, DTChanges, DTSettings, as_changes

if TYPE_CHECKING:
    import gymnasium as gym

    from sb3_equivariant.offline.windows import Episode


def dt_folder(run: Run) -> Path:
    """Where a run's ``dt-train`` writes its model folder: ``dt`` in the run's folder."""
    return run.dir / "dt"


def dt_command(run: Run, dataset: str, steps: int, conf: Path | None, changes: DTChanges, env: str | None = None) -> list[str]:
    """
    The ``sb3-equivariant dt-train`` command line of one run (one torch thread), with the user's ``changes`` as options
    (the run reads the other settings from the YAML file) and the user's ``env``.
    """
    command = [
        sys.executable, "-m", "sb3_equivariant.cli", "dt-train", "--dataset", dataset, "--model", run.arm,
        "--steps", str(steps), "--seed", str(run.seed), "--out", str(dt_folder(run)), "--threads", "1",
    ]  # fmt: skip
    if conf is not None:
        command += ["--conf", str(conf)]
    if env is not None:
        command += ["--env", env]
    return command + changes.options()


def dt_incomplete(result: RunResult, steps: int, eval_freq: int) -> str | None:
    """Why a ``dt-train`` result does not prove a complete run (it evaluates every ``eval_freq`` steps and at the end)."""
    expected = steps // eval_freq + (steps % eval_freq != 0)
    found = result.get("eval_timesteps", [])
    if len(found) != expected or found[-1] != steps:
        return f"{len(found)} of {expected} evaluations, the last at step {found[-1] if found else 0} of {steps}"
    return None


def dt_progress(run: Run) -> int | None:
    """The last ``step N`` line ``dt-train`` printed."""
    steps = re.findall(r"^step (\d+):", (run.dir / "log.txt").read_text(), flags=re.MULTILINE)
    return int(steps[-1]) if steps else None


def _checked_models(models: list[str] | None) -> list[str]:
    """The models to compare (default: every one), ``UserError`` unless they are distinct and known."""
    models = list(models or MODELS)
    unknown = [m for m in models if m not in MODELS]
    if unknown or len(set(models)) != len(models):
        raise UserError(f"models must be distinct, among {', '.join(MODELS)}; not {models}")
    return models


def _opened(dataset: str, env: str | None) -> tuple[Any, list[Episode], gym.Env, str]:
    """The dataset (a clear error now rather than in every run), its episodes, the env to evaluate in and its id."""
    from sb3_equivariant.offline.collect import load_episodes
    from sb3_equivariant.offline.envs import dataset_env, spec_id

    data, episodes = load_episodes(dataset)
    made = dataset_env(data, dataset, env)
    return data, episodes, made, spec_id(made)


def _digest(episodes: list[Episode]) -> str:
    """SHA-256 of the episodes' states, actions and rewards: a dataset written again under its name is another one."""
    digest = hashlib.sha256()
    for episode in episodes:
        for array in (episode.states, episode.actions, episode.rewards):
            digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


def dt_compare(
    dataset: str,
    seeds: int,
    steps: int,
    jobs: int,
    out: Path,
    *,
    models: list[str] | None = None,
    conf: Path | None = None,
    overwrite: bool = False,
    seed: int = 0,
    backend: Backend | None = None,
    env: str | None = None,
    changes: DTChanges | None = None,
    **values: Any,
) -> str:
    """
    Train each model over seeds ``seed .. seed + seeds - 1`` (one process per run, ``jobs`` at a time, finished runs kept) and
    aggregate evaluation returns, equivariance errors and gradient steps to the threshold (IQM, bootstrap intervals,
    equivariant / standard ratio) into ``out``.

    :param dataset: Minari dataset id
    :param seeds: Seeds per model
    :param steps: Gradient steps per run
    :param jobs: Runs at a time
    :param out: Results folder
    :param models: Among ``dt``, ``equiv-dt`` (default both)
    :param conf: DT YAML file
    :param overwrite: Delete what ``out`` holds first
    :param seed: The first seed
    :param backend: Where the runs execute (default: local child processes; ``RayBackend`` for a Ray cluster)
    :param env: The env to evaluate in, named by the user (default: the dataset's, if registered; see ``offline.envs``)
    :param changes: ``dt-train`` settings replacing the YAML entry's (``eval_freq``, ``eval_episodes``, ``hidden``, ...; the
        command line's ``DTChanges``)
    :param values: Or the same as keyword arguments (``hidden=32``)
    :return: The summary (also in ``out/summary.md``)
    :raises IncompleteResults: if a run failed or a model has no finished run (after writing the summary)
    """
    from sb3_equivariant.offline.train import dt_group

    changes = as_changes(changes, values)
    require_positive(seeds=seeds, steps=steps, jobs=jobs)
    require_non_negative(seed=seed)
    models = _checked_models(models)
    data, episodes, made, env_id = _opened(dataset, env)
    settings = DTSettings.for_env(env_id, conf, changes)
    folder_settings: Settings = {
        "command": "dt-compare",
        "dataset": dataset,
        "dataset_size": {"episodes": data.total_episodes, "steps": data.total_steps},
        "dataset_digest": _digest(episodes),
        "env": env_id,
        "steps": steps,
        "dt_settings": settings.to_dict(),
        "version": sb3_equivariant.__version__,
        "arms": {m: {"group": dt_group(m, env_id, made.observation_space, made.action_space).to_record()} for m in models},
    }
    made.close()
    run_kind = RunKind(
        command=lambda run: dt_command(run, dataset, steps, conf, changes, env),
        read=lambda run: json.loads((dt_folder(run) / "result.json").read_text()),
        incomplete=lambda result: dt_incomplete(result, steps, settings.eval_freq),
        progress=dt_progress,
        budget=steps,
        unit="gradient steps",
        models=("dt/model.pt",),
    )
    title = f"Decision Transformer on {dataset} ({env_id}): {', '.join(models)} ({plural(seeds, 'seed')}, {steps} steps)"
    reference = "equiv-dt" if "equiv-dt" in models else models[0]

    def summarize(results: list[FinishedRun], failures: list[str], folder: Path) -> str:
        return aggregate(
            results,
            models,
            folder,
            title=title,
            threshold=settings.threshold,
            budget=steps,
            failures=failures,
            reference=reference,
            unit="gradient steps",
        )

    seeds_range = range(seed, seed + seeds)
    return run_comparison(
        out,
        folder_settings,
        run_kind,
        models,
        seeds_range,
        jobs=jobs,
        summarize=summarize,
        overwrite=overwrite,
        backend=backend,
    )

"""
``compare``: train several arms (of the kinds ``arms.ARMS`` registers) over several seeds with rl_zoo3, one process per
(arm, seed), then aggregate evaluation returns, cumulative average returns, equivariance errors and timesteps to a
threshold with IQMs and bootstrap intervals, into CSVs, ``summary.md`` and figures.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from sb3_equivariant.experiments.arms import Arm, arms_docstring
from sb3_equivariant.experiments.backends import Backend
from sb3_equivariant.experiments.pipeline import run_comparison
from sb3_equivariant.experiments.records import FinishedRun
from sb3_equivariant.experiments.report import aggregate
from sb3_equivariant.experiments.runs import plural
from sb3_equivariant.experiments.zoo import ZooSettings, prepare

#: Deterministic evaluations during a run when ``eval_freq`` is not given (one every ``timesteps // 20``)
EVALUATIONS = 20


def compare_runs(
    settings: ZooSettings,
    arms: Sequence[str | Arm],
    out: Path,
    *,
    threshold: float | None = None,
    overwrite: bool = False,
    backend: Backend | None = None,
) -> str:
    """
    Run and aggregate a comparison; see the module docstring. Re-running the same command resumes: finished runs are
    kept, anything else runs again from scratch. Other settings on the same ``out`` are refused.

    :param settings: What the runs share; its ``eval_episodes`` are those of each evaluation, its ``eval_freq``
        defaults to timesteps / 20
    :param arms: The arms (``Arm``, or their names, ``KIND[=WEIGHT][:GROUP][+clock[=PERIOD]][@WIDTHS]``), of the kinds
        {arms}; see ``arms.arm_changes``. The first one's timesteps to threshold are divided by each other's
    :param out: Results folder
    :param threshold: Return for timesteps-to-threshold (default: the YAML's ``CumulativeReturnCallback`` threshold)
    :param overwrite: Delete what ``out`` holds first
    :param backend: Where the runs execute (default: local child processes; ``RayBackend`` for a Ray cluster)
    :return: The summary (also in ``out/summary.md``)
    :raises IncompleteResults: if a run failed or an arm has no finished run (after writing the summary)
    """
    settings = settings.with_eval_freq(EVALUATIONS)
    zoo = prepare(settings, arms, threshold=threshold)
    folder_settings = zoo.folder_settings("compare", eval_episodes=settings.eval_episodes, threshold=zoo.threshold)
    names = list(zoo.arms)
    seeds, timesteps = settings.seeds, settings.timesteps
    title = f"{settings.algo.upper()} on {settings.env_id}: {', '.join(names)} ({plural(seeds, 'seed')}, {timesteps} steps)"

    def summarize(results: list[FinishedRun], failures: list[str], folder: Path) -> str:
        return aggregate(results, names, folder, title=title, threshold=zoo.threshold, budget=timesteps, failures=failures)

    return run_comparison(
        out,
        folder_settings,
        zoo.kind(),
        names,
        settings.seed_range,
        jobs=settings.jobs,
        summarize=summarize,
        overwrite=overwrite,
        backend=backend,
    )


def compare(
    algo: str,
    env_id: str,
    seeds: int,
    timesteps: int,
    jobs: int,
    arms: Sequence[str | Arm],
    out: Path,
    *,
    conf: Path | None = None,
    eval_freq: int | None = None,
    eval_episodes: int = 10,
    threshold: float | None = None,
    overwrite: bool = False,
    seed: int = 0,
    hyperparams: list[str] | None = None,
    backend: Backend | None = None,
) -> str:
    """
    ``compare_runs`` with its settings as keywords: run and aggregate a comparison; see the module docstring.
    Re-running the same command resumes: finished runs are kept, anything else runs again from scratch. Other settings
    on the same ``out`` are refused.

    :param algo: rl_zoo3 algorithm name (``ppo``, ``td3``, ...)
    :param env_id: Gymnasium id with an entry in the YAML file
    :param seeds: Seeds per arm (``seed`` .. ``seed + seeds - 1``)
    :param timesteps: Training budget per run
    :param jobs: Runs at a time (one process each, one torch thread each)
    :param arms: The arms (``Arm``, or their names, ``KIND[=WEIGHT][:GROUP][+clock[=PERIOD]][@WIDTHS]``), of the kinds
        {arms}; see ``arms.arm_changes``. The first one's timesteps to threshold are divided by each other's
    :param out: Results folder
    :param conf: rl-zoo YAML file (default: the package's)
    :param eval_freq: Timesteps between deterministic evaluations (default: timesteps / 20)
    :param eval_episodes: Episodes per evaluation
    :param threshold: Return for timesteps-to-threshold (default: the YAML's ``CumulativeReturnCallback`` threshold)
    :param overwrite: Delete what ``out`` holds first
    :param seed: The first seed
    :param hyperparams: Changes to the YAML entry for every arm, as rl_zoo3's ``key:value`` (the arm's policy and the
        runner's callbacks are set after them)
    :param backend: Where the runs execute (default: local child processes; ``RayBackend`` for a Ray cluster)
    :return: The summary (also in ``out/summary.md``)
    :raises IncompleteResults: if a run failed or an arm has no finished run (after writing the summary)
    """
    settings = ZooSettings(
        algo=algo,
        env_id=env_id,
        seeds=seeds,
        timesteps=timesteps,
        jobs=jobs,
        eval_episodes=eval_episodes,
        seed=seed,
        eval_freq=eval_freq,
        conf=conf,
        hyperparams=tuple(hyperparams or ()),
    )
    return compare_runs(settings, arms, out, threshold=threshold, overwrite=overwrite, backend=backend)


for _documented in (compare_runs, compare):  # the arms' kinds as ARMS registers them (no docstrings under python -OO)
    if _documented.__doc__:
        _documented.__doc__ = _documented.__doc__.replace("{arms}", arms_docstring())

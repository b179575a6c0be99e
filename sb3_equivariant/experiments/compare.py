"""
``compare``: train several arms (equivariant, plain, augmented, mirror loss) over several seeds with rl_zoo3, one
process per (arm, seed), then aggregate evaluation returns, cumulative average returns, equivariance errors and timesteps to a
threshold with IQMs and bootstrap intervals, into CSVs, ``summary.md`` and figures.
"""

from __future__ import annotations

from pathlib import Path

from sb3_equivariant.errors import UserError, require_finite
from sb3_equivariant.experiments.backends import Backend, ProcessBackend
from sb3_equivariant.experiments.folder import check_folder_free, output_folder
from sb3_equivariant.experiments.report import aggregate
from sb3_equivariant.experiments.runner import Runner
from sb3_equivariant.experiments.runs import Run, check_outcome, plural
from sb3_equivariant.experiments.zoo import (
    arm_changes,
    check_arm_groups,
    command,
    prepare,
    yaml_threshold,
    zoo_settings,
    zoo_spec,
)


def compare(algo: str, env_id: str, seeds: int, timesteps: int, jobs: int, arms: list[str], out: Path, *,
            conf: Path | None = None, eval_freq: int | None = None, eval_episodes: int = 10,
            threshold: float | None = None, overwrite: bool = False, seed: int = 0,
            hyperparams: list[str] | None = None, backend: Backend | None = None) -> str:  # fmt: skip
    """
    Run and aggregate a comparison; see the module docstring. Re-running the same command resumes: finished runs are
    kept, anything else runs again from scratch. Other settings on the same ``out`` are refused.

    :param algo: rl_zoo3 algorithm name (``ppo``, ``td3``, ...)
    :param env_id: Gymnasium id with an entry in the YAML file
    :param seeds: Seeds per arm (``seed`` .. ``seed + seeds - 1``)
    :param timesteps: Training budget per run
    :param jobs: Runs at a time (one process each, one torch thread each)
    :param arms: Among ``EquivMlpPolicy``, ``EquivMlpPolicy:GROUP``, ``MlpPolicy``, ``augmented`` (``MlpPolicy``
        with ``SymmetricRolloutBuffer`` for PPO and A2C, ``SymmetricReplayBuffer`` off-policy), ``mirror-loss``
        (``MirrorLossMlpPolicy``: PPO, A2C, SAC); see ``zoo.arm_changes``. The first one's timesteps to threshold are
        divided by each other's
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
    eval_freq = eval_freq if eval_freq is not None else max(timesteps // 20, 1)
    require_finite(threshold=threshold)
    if not arms or len(set(arms)) != len(arms):
        raise UserError(f"arms must be distinct and at least one, not {arms}")
    for arm in arms:  # an unknown arm, or one the algorithm has no form of, is refused before anything else
        arm_changes(arm, {}, algo)
    conf, overrides, entry = prepare(
        algo,
        env_id,
        conf=conf,
        hyperparams=hyperparams,
        seeds=seeds,
        seed=seed,
        timesteps=timesteps,
        jobs=jobs,
        eval_freq=eval_freq,
        eval_episodes=eval_episodes,
    )
    check_arm_groups(arms, env_id)
    threshold = threshold if threshold is not None else yaml_threshold(entry)
    # the settings hold each arm's changes: an unknown arm or group is refused here, before any run starts
    settings = zoo_settings("compare", algo, env_id, entry, arms, timesteps=timesteps, eval_freq=eval_freq,
                            eval_episodes=eval_episodes, threshold=threshold, hyperparams=overrides)  # fmt: skip
    spec = zoo_spec(
        algo, env_id, timesteps, eval_freq, int(entry.get("n_envs", 1)),
        lambda run: command(run, algo=algo, env_id=env_id, conf=conf, entry=entry, timesteps=timesteps, eval_freq=eval_freq,
                            eval_episodes=eval_episodes, threshold=threshold, overrides=overrides),
    )  # fmt: skip
    check_folder_free(out)  # before a Ray backend takes its time to start
    with backend or ProcessBackend() as backend, output_folder(out, settings, overwrite) as out:
        runs = [Run(arm, s, out) for arm in arms for s in range(seed, seed + seeds)]
        results, failures = Runner(spec, jobs, backend=backend).run_all(runs)
        title = f"{algo.upper()} on {env_id}: {', '.join(arms)} ({plural(seeds, 'seed')}, {timesteps} steps)"
        summary = aggregate(results, arms, out, title, threshold, timesteps, failures)
    print(summary, flush=True)
    check_outcome(results, failures, arms, out)
    return summary

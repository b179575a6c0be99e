"""
``generalize``: train on initial states from one side of the mirror only, then evaluate on that side and on the
mirrored side (paired, exactly mirrored initial states). An equivariant agent acts identically on both sides; a
plain one has to have learnt the other side from what it saw. This tests the generalisation claim directly.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np

from sb3_equivariant.errors import UserError
from sb3_equivariant.experiments.backends import Backend
from sb3_equivariant.experiments.entries import algorithm_class
from sb3_equivariant.experiments.pipeline import run_comparison
from sb3_equivariant.experiments.records import FinishedRun, RunResult
from sb3_equivariant.experiments.report import MIN_SEEDS_FOR_INTERVALS, cell
from sb3_equivariant.experiments.runs import Run, plural
from sb3_equivariant.experiments.zoo import ZooSettings, prepare, zoo_folder, zoo_result
from sb3_equivariant.files import atomic_write
from sb3_equivariant.wrappers import OneSideReset

ARMS = ["EquivMlpPolicy", "MlpPolicy"]
#: Episodes of the evaluations during training (the final one on each side has its own count)
TRAINING_EVAL_EPISODES = 5
#: Deterministic evaluations during a run when ``eval_freq`` is not given (one every ``timesteps // 10``)
EVALUATIONS = 10


def side_returns(model, env_id: str, side: int, coordinate: int | None, episodes: int) -> np.ndarray:
    """Deterministic returns from initial states on one side; episode i resets with seed 10_000 + i on both sides."""
    env = OneSideReset(gym.make(env_id), side=side, coordinate=coordinate)
    returns = []
    for i in range(episodes):
        obs, _ = env.reset(seed=10_000 + i)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return np.array(returns)


def generalize_result(run: Run, algo: str, env_id: str, coordinate: int | None, episodes: int) -> RunResult:
    """A trained run's result with its mean returns on the trained side and on the mirrored side."""
    result = zoo_result(run, algo, env_id)
    model = algorithm_class(algo).load(zoo_folder(run, algo, env_id) / f"{env_id.replace('/', '-')}.zip", device="cpu")
    result["trained_side"] = float(side_returns(model, env_id, +1, coordinate, episodes).mean())
    result["mirrored_side"] = float(side_returns(model, env_id, -1, coordinate, episodes).mean())
    return result


def generalize_runs(
    settings: ZooSettings,
    out: Path,
    *,
    coordinate: int | None = None,
    overwrite: bool = False,
    backend: Backend | None = None,
) -> str:
    """
    Train both arms on one side (``side=+1`` of ``coordinate``), evaluate on both sides, write ``generalize.csv``
    and ``summary.md``.

    :param settings: What the runs share (an env whose group carries simulator-state matrices); its ``eval_episodes``
        are those of the final evaluation on each side, its ``eval_freq`` (of the 5-episode evaluations during
        training) defaults to timesteps / 10
    :param out: Results folder
    :param coordinate: Observation coordinate that decides the side (default: the first one the mirror negates)
    :param overwrite: Delete what ``out`` holds first
    :param backend: Where the runs execute (default: local child processes; ``RayBackend`` for a Ray cluster)
    :return: The summary
    :raises IncompleteResults: if a run failed (after writing the summary)
    """
    settings = settings.with_eval_freq(EVALUATIONS)
    wrapper = repr([{"sb3_equivariant.wrappers.OneSideReset": {"side": 1, "coordinate": coordinate}}])
    training = replace(settings, eval_episodes=TRAINING_EVAL_EPISODES)  # the evaluations during training
    zoo = prepare(training, ARMS, extra={"env_wrapper": wrapper})
    algo, env_id, episodes = settings.algo, settings.env_id, settings.eval_episodes
    try:  # the side's coordinate and the group's simulator matrices, checked before any run
        OneSideReset(gym.make(env_id), side=1, coordinate=coordinate).close()
    except ValueError as error:
        raise UserError(str(error)) from None
    folder_settings = zoo.folder_settings("generalize", coordinate=coordinate, eval_episodes=episodes)
    kind = zoo.kind(
        read=lambda run: generalize_result(run, algo, env_id, coordinate, episodes),
        numbers=("trained_side", "mirrored_side"),
    )

    def summarize(results: list[FinishedRun], failures: list[str], folder: Path) -> str:
        return generalize_summary(
            results,
            failures,
            folder,
            algo=algo,
            env_id=env_id,
            timesteps=settings.timesteps,
            coordinate=coordinate,
            episodes=episodes,
        )

    return run_comparison(
        out,
        folder_settings,
        kind,
        ARMS,
        settings.seed_range,
        jobs=settings.jobs,
        summarize=summarize,
        overwrite=overwrite,
        backend=backend,
    )


def generalize(
    algo: str,
    env_id: str,
    seeds: int,
    timesteps: int,
    jobs: int,
    out: Path,
    *,
    coordinate: int | None = None,
    eval_episodes: int = 20,
    conf: Path | None = None,
    overwrite: bool = False,
    seed: int = 0,
    hyperparams: list[str] | None = None,
    eval_freq: int | None = None,
    backend: Backend | None = None,
) -> str:
    """
    ``generalize_runs`` with its settings as keywords: train both arms on one side (``side=+1`` of ``coordinate``),
    evaluate on both sides, write ``generalize.csv`` and ``summary.md``.

    :param algo: rl_zoo3 algorithm name
    :param env_id: Gymnasium id whose group carries simulator-state matrices
    :param seeds: Seeds per arm (``seed`` .. ``seed + seeds - 1``)
    :param timesteps: Training budget per run
    :param jobs: Runs at a time
    :param out: Results folder
    :param coordinate: Observation coordinate that decides the side (default: the first one the mirror negates)
    :param eval_episodes: Episodes of the final evaluation on each side
    :param conf: rl-zoo YAML file (default: the package's)
    :param overwrite: Delete what ``out`` holds first
    :param seed: The first seed
    :param hyperparams: Changes to the YAML entry, as rl_zoo3's ``key:value``
    :param eval_freq: Timesteps between the (5-episode) evaluations during training (default: timesteps / 10)
    :param backend: Where the runs execute (default: local child processes; ``RayBackend`` for a Ray cluster)
    :return: The summary
    :raises IncompleteResults: if a run failed (after writing the summary)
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
    return generalize_runs(settings, out, coordinate=coordinate, overwrite=overwrite, backend=backend)


def generalize_summary(
    results: list[FinishedRun],
    failures: list[str],
    out: Path,
    *,
    algo: str,
    env_id: str,
    timesteps: int,
    coordinate: int | None,
    episodes: int,
) -> str:
    """Write ``generalize.csv`` and ``summary.md``: per arm, returns on both sides and their gap."""
    rows = [
        (r["arm"], r["seed"], r["trained_side"], r["mirrored_side"], r["trained_side"] - r["mirrored_side"]) for r in results
    ]
    lines = ["arm,seed,trained_side_return,mirrored_side_return,gap"] + [",".join(map(str, row)) for row in rows]
    atomic_write(out / "generalize.csv", "\n".join(lines) + "\n")
    fewest = min((sum(r[0] == arm for r in rows) for arm in ARMS), default=0)
    enough = fewest >= MIN_SEEDS_FOR_INTERVALS
    intervals = "95% bootstrap intervals" if enough else f"no intervals (fewer than {MIN_SEEDS_FOR_INTERVALS} seeds)"
    lines = [
        f"# Generalisation to the mirrored side: {algo.upper()} on {env_id}",
        "",
        f"Trained {timesteps} steps from initial states with observation coordinate "
        f"{'(first negated)' if coordinate is None else coordinate} > 0 only; evaluated deterministically on "
        f"{plural(episodes, 'initial state')} of that side and on exactly their mirror images. IQM over seeds, {intervals}.",
        "",
        "| arm | seeds | trained side | mirrored side | gap (trained - mirrored) | largest gap of a seed |",
        "|---|---|---|---|---|---|",
    ]
    for arm in ARMS:
        arm_rows = np.array([r[2:] for r in rows if r[0] == arm])
        if not len(arm_rows):
            lines.append(f"| {arm} | 0 | no finished runs | | | |")
            continue
        cells = " | ".join(cell(arm_rows[:, i]) for i in range(3))
        lines.append(f"| {arm} | {len(arm_rows)} | {cells} | {np.abs(arm_rows[:, 2]).max():.1f} |")
    if failures:
        lines += ["", "## Failed runs", ""] + [f"- {f}" for f in failures]
    summary = "\n".join(lines) + "\n"
    atomic_write(out / "summary.md", summary)
    return summary

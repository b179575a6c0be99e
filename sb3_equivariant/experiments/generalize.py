"""
``generalize``: train on initial states from one side of the mirror only, then evaluate on that side and on the
mirrored side (paired, exactly mirrored initial states). An equivariant agent acts identically on both sides; a
plain one has to have learnt the other side from what it saw. This tests the generalisation claim directly.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from sb3_equivariant.errors import UserError
from sb3_equivariant.experiments.backends import Backend, ProcessBackend
from sb3_equivariant.experiments.folder import check_folder_free, output_folder
from sb3_equivariant.experiments.report import MIN_SEEDS_FOR_INTERVALS, cell
from sb3_equivariant.experiments.runner import Runner
from sb3_equivariant.experiments.runs import Run, check_outcome, plural
from sb3_equivariant.experiments.zoo import command, prepare, yaml_threshold, zoo_folder, zoo_result, zoo_settings, zoo_spec
from sb3_equivariant.files import atomic_write
from sb3_equivariant.wrappers import OneSideReset

ARMS = ["EquivMlpPolicy", "MlpPolicy"]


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


def generalize_result(run: Run, algo: str, env_id: str, coordinate: int | None, episodes: int) -> dict:
    """A trained run's result with its mean returns on the trained side and on the mirrored side."""
    from rl_zoo3 import ALGOS

    result = zoo_result(run, algo, env_id)
    model = ALGOS[algo].load(zoo_folder(run, algo, env_id) / f"{env_id.replace('/', '-')}.zip", device="cpu")
    result["trained_side"] = float(side_returns(model, env_id, +1, coordinate, episodes).mean())
    result["mirrored_side"] = float(side_returns(model, env_id, -1, coordinate, episodes).mean())
    return result


def generalize(algo: str, env_id: str, seeds: int, timesteps: int, jobs: int, out: Path, *, coordinate: int | None = None,
               eval_episodes: int = 20, conf: Path | None = None, overwrite: bool = False, seed: int = 0,
               hyperparams: list[str] | None = None, eval_freq: int | None = None,
               backend: Backend | None = None) -> str:  # fmt: skip
    """
    Train both arms on one side (``side=+1`` of ``coordinate``), evaluate on both sides, write ``generalize.csv``
    and ``summary.md``.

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
    eval_freq = eval_freq if eval_freq is not None else max(timesteps // 10, 1)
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
    try:  # the side's coordinate and the group's simulator matrices, checked before any run
        OneSideReset(gym.make(env_id), side=1, coordinate=coordinate).close()
    except ValueError as error:
        raise UserError(str(error)) from None
    threshold = yaml_threshold(entry)
    settings = zoo_settings("generalize", algo, env_id, entry, ARMS, timesteps=timesteps, eval_freq=eval_freq,
                            coordinate=coordinate, eval_episodes=eval_episodes, hyperparams=overrides)  # fmt: skip
    wrapper = repr([{"sb3_equivariant.wrappers.OneSideReset": {"side": 1, "coordinate": coordinate}}])
    spec = zoo_spec(
        algo, env_id, timesteps, eval_freq, int(entry.get("n_envs", 1)),
        lambda run: command(run, algo=algo, env_id=env_id, conf=conf, entry=entry, timesteps=timesteps, eval_freq=eval_freq,
                            eval_episodes=5, threshold=threshold, extra={"env_wrapper": wrapper}, overrides=overrides),
        read=lambda run: generalize_result(run, algo, env_id, coordinate, eval_episodes),
        numbers=("trained_side", "mirrored_side"),
    )  # fmt: skip
    check_folder_free(out)  # before a Ray backend takes its time to start
    with backend or ProcessBackend() as backend, output_folder(out, settings, overwrite) as out:
        runs = [Run(arm, s, out) for arm in ARMS for s in range(seed, seed + seeds)]
        results, failures = Runner(spec, jobs, backend=backend).run_all(runs)
        summary = generalize_summary(results, failures, algo, env_id, timesteps, coordinate, eval_episodes, out)
    print(summary, flush=True)
    check_outcome(results, failures, ARMS, out)
    return summary


def generalize_summary(results: list[dict], failures: list[str], algo: str, env_id: str, timesteps: int,
                       coordinate: int | None, episodes: int, out: Path) -> str:  # fmt: skip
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

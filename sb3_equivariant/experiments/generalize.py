"""
``generalize``: train on initial states from one side of the mirror only, then evaluate on that side and on the
mirrored side (paired, exactly mirrored initial states). An equivariant agent acts identically on both sides; a
plain one has to have learnt the other side from what it saw. This tests the generalisation claim directly.
"""

from __future__ import annotations

import csv
import glob
from pathlib import Path

import gymnasium as gym
import numpy as np
from rl_zoo3 import ALGOS

from sb3_equivariant.experiments import stats
from sb3_equivariant.experiments.compare import (
    Run,
    command,
    default_conf,
    run_all,
    yaml_entry,
    yaml_threshold,
    zoo_result,
)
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


def generalize(algo: str, env_id: str, seeds: int, timesteps: int, jobs: int, out: Path, coordinate: int | None = None,
               episodes: int = 20, conf: Path | None = None) -> str:  # fmt: skip
    """
    Train both arms on one side (``side=+1`` of ``coordinate``), evaluate on both sides, write ``generalize.csv``
    and ``summary.md``.

    :param algo: rl_zoo3 algorithm name
    :param env_id: Gymnasium id whose group carries simulator-state matrices
    :param seeds: Seeds per arm
    :param timesteps: Training budget per run
    :param jobs: Runs at a time
    :param out: Results folder
    :param coordinate: Observation coordinate that decides the side (default: the first one the mirror negates)
    :param episodes: Evaluation episodes per side
    :param conf: rl-zoo YAML file (default: the package's)
    :return: The summary
    """
    conf = Path(conf) if conf is not None else default_conf(algo)
    threshold = yaml_threshold(yaml_entry(conf, env_id))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    wrapper = repr([{"sb3_equivariant.wrappers.OneSideReset": {"side": 1, "coordinate": coordinate}}])
    runs = [Run(arm, seed, out) for arm in ARMS for seed in range(seeds)]
    eval_freq = max(timesteps // 10, 1)
    results, failures = run_all(
        runs,
        lambda run: command(run, algo, env_id, conf, timesteps, eval_freq, 5, threshold, extra={"env_wrapper": wrapper}),
        lambda run: zoo_result(run, algo, env_id),
        jobs,
    )
    finished = {(r["arm"], r["seed"]) for r in results}
    rows = []
    for run in runs:
        if (run.arm, run.seed) not in finished:
            continue
        path = sorted(glob.glob(str(run.dir / "zoo" / algo / f"{env_id}_*" / f"{env_id}.zip")))[-1]
        model = ALGOS[algo].load(path, device="cpu")
        trained = side_returns(model, env_id, +1, coordinate, episodes)
        mirrored = side_returns(model, env_id, -1, coordinate, episodes)
        rows.append((run.arm, run.seed, trained.mean(), mirrored.mean(), trained.mean() - mirrored.mean()))
        print(f"{run.arm} seed {run.seed}: trained side {trained.mean():.1f}, mirrored side {mirrored.mean():.1f}", flush=True)
    with (out / "generalize.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["arm", "seed", "trained_side_return", "mirrored_side_return", "gap"])
        writer.writerows(rows)
    lines = [
        f"# Generalisation to the mirrored side: {algo.upper()} on {env_id}",
        "",
        f"Trained {timesteps} steps from initial states with observation coordinate "
        f"{'(first negated)' if coordinate is None else coordinate} > 0 only; evaluated deterministically on {episodes} "
        "initial states of that side and on exactly their mirror images. IQM over seeds, 95% bootstrap intervals.",
        "",
        "| arm | seeds | trained side | mirrored side | gap (trained - mirrored) | largest gap of a seed |",
        "|---|---|---|---|---|---|",
    ]
    for arm in ARMS:
        arm_rows = np.array([r[2:] for r in rows if r[0] == arm])
        if not len(arm_rows):
            continue
        cells = [stats.iqm_ci(arm_rows[:, i]) for i in range(3)]
        text = " | ".join(f"{p:.1f} [{lo:.1f}, {hi:.1f}]" for p, lo, hi in cells)
        lines.append(f"| {arm} | {len(arm_rows)} | {text} | {np.abs(arm_rows[:, 2]).max():.1f} |")
    if failures:
        lines += ["", "## Failed runs", ""] + [f"- {f}" for f in failures]
    summary = "\n".join(lines) + "\n"
    (out / "summary.md").write_text(summary)
    print(summary)
    return summary

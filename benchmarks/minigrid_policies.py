"""
What the final policies of a MiniGrid comparison do: per run, the return of seeded episodes, how often each action is
taken, and the share of the steps whose view is its own mirror image (the mirror fixes it, so an equivariant policy
gives turn-left and turn-right one probability, or one Q-value, there). PPO: the stochastic policy (as in training) and
its entropy. DQN: the greedy policy (as in evaluation), the share of its steps where the chosen action's Q-value ties
another's exactly (``argmax`` then takes the first: turn left before turn right), and the share of episodes that run
out of time. Reads each run's saved model (``runs/ARM/seedN/zoo/``, kept beside the committed records). Writes
``benchmarks/results/minigrid_policies-FOLDER.md``.

    python benchmarks/minigrid_policies.py docs/results/ppo-MiniGrid-DoorKey-5x5-v0 [--episodes 10]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import gymnasium as gym
import minigrid  # noqa: F401  (registers the MiniGrid envs)
import numpy as np
import torch as th
from minigrid.wrappers import ImgObsWrapper
from stable_baselines3 import DQN, PPO

import sb3_equivariant  # noqa: F401  (registers the policy names)
from sb3_equivariant.groups import get_group

ROOT = Path(__file__).resolve().parent.parent
ACTIONS = ("left", "right", "forward", "pickup", "drop", "toggle", "done")


def _choose(model: PPO | DQN, obs: np.ndarray) -> tuple[int, float]:
    """
    The action a model takes on a view and what goes with it: PPO's sample and its distribution's entropy; DQN's greedy
    action and 1.0 if its Q-value ties another's exactly (else 0.0).
    """
    batch = th.as_tensor(obs.transpose(2, 0, 1)[None])
    with th.no_grad():
        if isinstance(model, DQN):
            q_values = model.q_net(batch)[0]
            action = int(q_values.argmax())
            return action, float(int((q_values == q_values[action]).sum()) > 1)
        distribution = model.policy.get_distribution(batch).distribution
        return int(distribution.sample()), float(distribution.entropy())


def walk(model: PPO | DQN, env_id: str, episodes: int) -> dict[str, float | list[float]]:
    """Seeded episodes of a model: mean return, action frequencies, symmetric views, ``_choose``'s mean, time-outs."""
    env, mirror = ImgObsWrapper(gym.make(env_id)), get_group(env_id)
    counts, symmetric, measured, returns, timed_out = np.zeros(len(ACTIONS)), 0, [], [], 0
    for episode in range(episodes):
        obs, _ = env.reset(seed=1000 + episode)
        terminated = truncated = False
        total = 0.0
        while not (terminated or truncated):
            action, value = _choose(model, obs)
            counts[action] += 1
            measured.append(value)
            symmetric += int(np.array_equal(obs, mirror.transform_obs(1, obs)))
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
        returns.append(total)
        timed_out += int(truncated and not terminated)
    steps = counts.sum()
    return {
        "return": float(np.mean(returns)),
        "actions": (counts / steps).tolist(),
        "symmetric": symmetric / steps,
        "measured": float(np.mean(measured)),
        "timed_out": timed_out / episodes,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", type=Path)
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args()
    th.set_num_threads(1)
    th.manual_seed(0)
    settings = json.loads((args.folder / "settings.json").read_text())
    env_id, algo = settings["env"], settings["algo"]
    greedy = algo == "dqn"
    what = (
        "its greedy policy (as in evaluation); tied: the share of steps whose greedy action's Q-value ties another's"
        if greedy
        else "its stochastic policy"
    )
    lines = [
        f"# What the final policies of `{args.folder.name}` do",
        "",
        f"Made by `python benchmarks/minigrid_policies.py {' '.join(sys.argv[1:])}`: each run's final model, "
        f"{args.episodes} seeded episodes of {what} (seeds 1000, 1001, ...). Actions: the share of steps "
        "each is taken; symmetric views: the share of steps whose view is its own mirror image"
        + ("; timed out: the share of episodes that end by running out of steps." if greedy else "."),
        "",
        "| arm | seed | mean return | "
        + " | ".join(ACTIONS)
        + (" | symmetric views | tied | timed out |" if greedy else " | symmetric views | entropy |"),
        "|---|---|---|" + "---|" * len(ACTIONS) + ("---|---|---|" if greedy else "---|---|"),
    ]
    for arm_folder in sorted((args.folder / "runs").iterdir()):
        for seed_folder in sorted(arm_folder.iterdir(), key=lambda p: int(p.name.removeprefix("seed"))):
            found = sorted(
                seed_folder.glob(f"zoo/{algo}/{env_id}_*/{env_id}.zip"), key=lambda p: int(p.parent.name.rsplit("_", 1)[1])
            )
            if not found:
                continue
            model = (DQN if greedy else PPO).load(found[-1], device="cpu")
            row = walk(model, env_id, args.episodes)
            shares = " | ".join(f"{share:.2f}" for share in row["actions"])  # type: ignore[union-attr]
            tail = f"{row['measured']:.2f} | {row['timed_out']:.2f}" if greedy else f"{row['measured']:.2f}"
            lines.append(
                f"| {arm_folder.name} | {seed_folder.name.removeprefix('seed')} | {row['return']:.2f} | {shares} | "
                f"{row['symmetric']:.2f} | {tail} |"
            )
            print(lines[-1], flush=True)
    out = ROOT / "benchmarks" / "results" / f"minigrid_policies-{args.folder.name}.md"
    out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

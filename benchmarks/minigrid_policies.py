"""
What the final policies of a MiniGrid comparison do: per run, the return of seeded stochastic episodes (as in
training), how often each action is taken, the share of the steps whose view is its own mirror image (the mirror fixes
it, so an equivariant policy gives turn-left and turn-right one probability there), and the policy's entropy. Reads
each run's saved model (``runs/ARM/seedN/zoo/``, kept beside the committed records). Writes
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
from stable_baselines3 import PPO

import sb3_equivariant  # noqa: F401  (registers the policy names)
from sb3_equivariant.groups import get_group

ROOT = Path(__file__).resolve().parent.parent
ACTIONS = ("left", "right", "forward", "pickup", "drop", "toggle", "done")


def walk(model: PPO, env_id: str, episodes: int) -> dict[str, float | list[float]]:
    """Seeded stochastic episodes of a model: mean return, action frequencies, symmetric views, entropy."""
    env, mirror = ImgObsWrapper(gym.make(env_id)), get_group(env_id)
    counts, symmetric, entropies, returns = np.zeros(len(ACTIONS)), 0, [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=1000 + episode)
        done, total = False, 0.0
        while not done:
            with th.no_grad():
                distribution = model.policy.get_distribution(th.as_tensor(obs.transpose(2, 0, 1)[None])).distribution
            action = int(distribution.sample())
            counts[action] += 1
            entropies.append(float(distribution.entropy()))
            symmetric += int(np.array_equal(obs, mirror.transform_obs(1, obs)))
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    steps = counts.sum()
    return {
        "return": float(np.mean(returns)),
        "actions": (counts / steps).tolist(),
        "symmetric": symmetric / steps,
        "entropy": float(np.mean(entropies)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", type=Path)
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args()
    th.set_num_threads(1)
    th.manual_seed(0)
    settings = json.loads((args.folder / "settings.json").read_text())
    env_id = settings["env"]
    lines = [
        f"# What the final policies of `{args.folder.name}` do",
        "",
        f"Made by `python benchmarks/minigrid_policies.py {' '.join(sys.argv[1:])}`: each run's final model, "
        f"{args.episodes} seeded episodes of its stochastic policy (seeds 1000, 1001, ...). Actions: the share of steps "
        "each is taken; symmetric views: the share of steps whose view is its own mirror image.",
        "",
        "| arm | seed | mean return | " + " | ".join(ACTIONS) + " | symmetric views | entropy |",
        "|---|---|---|" + "---|" * len(ACTIONS) + "---|---|",
    ]
    for arm_folder in sorted((args.folder / "runs").iterdir()):
        for seed_folder in sorted(arm_folder.iterdir(), key=lambda p: int(p.name.removeprefix("seed"))):
            found = sorted(
                seed_folder.glob(f"zoo/ppo/{env_id}_*/{env_id}.zip"), key=lambda p: int(p.parent.name.rsplit("_", 1)[1])
            )
            if not found:
                continue
            model = PPO.load(found[-1], device="cpu")
            row = walk(model, env_id, args.episodes)
            shares = " | ".join(f"{share:.2f}" for share in row["actions"])  # type: ignore[union-attr]
            lines.append(
                f"| {arm_folder.name} | {seed_folder.name.removeprefix('seed')} | {row['return']:.2f} | {shares} | "
                f"{row['symmetric']:.2f} | {row['entropy']:.2f} |"
            )
            print(lines[-1], flush=True)
    out = ROOT / "benchmarks" / "results" / f"minigrid_policies-{args.folder.name}.md"
    out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

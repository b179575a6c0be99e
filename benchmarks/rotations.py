"""
Exact at every angle: the equivariance errors of SAC, TD3 and PPO on Reacher-v5 with the continuous rotation groups
(``Reacher-v5/SO2``, ``/O2``) against the cyclic ones (``/C4``, ``/C8``) and the plain network, at initialisation and
after training. Every policy is measured against SO(2) at 64 random angles (and its own group's error: for C_N its
grid, for SO(2) and O(2) random angles and reflections) on 1,000 states its trained policy visits. Writes
``benchmarks/results/rotations.md``.

    python benchmarks/rotations.py [--timesteps 5000] [--ppo-timesteps 20000]
"""

import os

os.environ.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")

import argparse
from pathlib import Path

import numpy as np
import torch as th
from equivariance import visited_states
from stable_baselines3 import PPO, SAC, TD3

import sb3_equivariant  # noqa: F401
from sb3_equivariant.groups import RotationSpec
from sb3_equivariant.metrics import (
    off_grid_equivariance_error,
    policy_equivariance_error,
    q_invariance_error,
    value_invariance_error,
)

RESULTS = Path(__file__).resolve().parent / "results" / "rotations.md"
ARMS = [
    "EquivMlpPolicy:Reacher-v5/SO2",
    "EquivMlpPolicy:Reacher-v5/O2",
    "EquivMlpPolicy:Reacher-v5/C4",
    "EquivMlpPolicy:Reacher-v5/C8",
    "MlpPolicy",
]
ANGLES = RotationSpec.random_angles(64, seed=1)


def errors(model, obs: np.ndarray, group: str | None) -> list[float]:
    """Own-group policy error, SO(2) error at random angles, and the value / Q error against the arm's group."""
    against = group or "Reacher-v5/C4"
    own = policy_equivariance_error(model, obs, group=against)
    any_angle = off_grid_equivariance_error(model, obs, angles=ANGLES, group="Reacher-v5/SO2")
    if isinstance(model, PPO):
        second = value_invariance_error(model, obs, group=against)
    else:
        actions = np.random.default_rng(0).uniform(-1, 1, size=(len(obs), 2)).astype(np.float32)
        second = q_invariance_error(model, obs, actions, group=against)
    return [own, any_angle, second]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=5_000)
    parser.add_argument("--ppo-timesteps", type=int, default=20_000)
    args = parser.parse_args()
    th.set_num_threads(1)
    lines = [
        "# Equivariance errors of the rotation groups (Reacher-v5)",
        "",
        f"Command: `python benchmarks/rotations.py --timesteps {args.timesteps} --ppo-timesteps {args.ppo_timesteps}`. "
        "Seed 0, net_arch (64, 64); SAC and TD3 with 1,000 learning starts, PPO with SB3's defaults. Own group: the "
        "policy's error to its own group (a C_N grid; SO(2) and O(2) at 8 random angles, O(2) half of them "
        "reflected; the plain network against C4); any angle: the mean |pi(F(theta) s) - G(theta) pi(s)| at 64 random "
        "angles of SO(2); value or Q: the invariance error to the own group (Q over both critics, actions uniform in "
        "[-1, 1]). 1,000 states visited by the trained policy.",
        "",
        "| algo | arm | own group at init | own group trained | any angle at init | any angle trained "
        "| value or Q at init | value or Q trained |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for algo, steps in ((SAC, args.timesteps), (TD3, args.timesteps), (PPO, args.ppo_timesteps)):
        for arm in ARMS:
            policy, _, group = arm.partition(":")
            kwargs = dict(net_arch=[64, 64], **({"group": group} if group else {}))
            options = {} if algo is PPO else {"learning_starts": 1000}
            model = algo(policy, "Reacher-v5", policy_kwargs=kwargs, seed=0, device="cpu", **options)
            init_states = visited_states("Reacher-v5", model)
            init = errors(model, init_states, group or None)
            model.learn(steps)
            trained = errors(model, visited_states("Reacher-v5", model), group or None)
            cells = [f"{v:.1e}" for pair in zip(init, trained) for v in pair]
            lines.append(f"| {algo.__name__} | {arm} | " + " | ".join(cells) + " |")
            print(lines[-1], flush=True)
    RESULTS.write_text("\n".join(lines) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()

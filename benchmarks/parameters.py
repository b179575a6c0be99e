"""
Trainable parameters of PPO's actor-critic policies (both networks, the log-std included) with the same hidden units
for every network: ``MlpPolicy`` at 64 x 64 against ``EquivMlpPolicy`` at several widths, for the envs of the
locomotion comparison. An equivariant layer between regular representations of a group of order |G| has 1/|G| of
a plain layer's free coefficients, so equal parameters need about sqrt(|G|) times the units. Writes
``benchmarks/results/parameters.md``.

    python benchmarks/parameters.py
"""

import sys
from pathlib import Path

import gymnasium as gym
import torch as th
from stable_baselines3 import PPO

import sb3_equivariant  # noqa: F401

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "parameters.md"
ENVS = ("CartPole-v1", "Walker2d-v5", "Swimmer-v5", "Ant-v5")
WIDTHS = (64, 90, 96, 128)


def parameters(policy: str, env: gym.Env, width: int) -> int:
    model = PPO(policy, env, policy_kwargs=dict(net_arch=[width, width]), device="cpu")
    return sum(p.numel() for p in model.policy.parameters() if p.requires_grad)


def main() -> None:
    th.set_num_threads(1)
    lines = [
        "# Trainable parameters of PPO policies",
        "",
        "Command: `python benchmarks/parameters.py`. Both networks (actor and critic, `net_arch=[w, w]`) and the "
        "log-std; the equivariant counts are free coefficients, the parameters the optimiser updates.",
        "",
        f"| env | MlpPolicy 64 x 64 | {' | '.join(f'EquivMlpPolicy {w} x {w}' for w in WIDTHS)} |",
        f"|---|---|{'---|' * len(WIDTHS)}",
    ]
    for env_id in ENVS:
        env = gym.make(env_id)
        plain = parameters("MlpPolicy", env, 64)
        counts = [parameters("EquivMlpPolicy", env, w) for w in WIDTHS]
        lines.append(f"| {env_id} | {plain:,} | {' | '.join(f'{c:,} ({c / plain:.2f}x)' for c in counts)} |")
        print(lines[-1], flush=True)
        env.close()
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text("\n".join(lines) + "\n")
    print(f"wrote {RESULTS.relative_to(ROOT)}", file=sys.stderr)


if __name__ == "__main__":
    main()

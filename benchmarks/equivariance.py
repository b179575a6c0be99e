"""
Equivariance and invariance errors of PPO and A2C policies on CartPole-v1 and InvertedPendulum-v5, equivariant
against plain ``MlpPolicy``, at initialisation and after training. Writes ``benchmarks/results/equivariance.md``.

    python benchmarks/equivariance.py [--timesteps 20000]
"""

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import A2C, PPO

import sb3_equivariant  # noqa: F401
from sb3_equivariant.metrics import policy_equivariance_error, value_invariance_error

RESULTS = Path(__file__).resolve().parent / "results" / "equivariance.md"


def visited_states(env_id: str, model, n: int = 1000, seed: int = 1) -> np.ndarray:
    """Observations met by the model's own policy (stochastic), over several episodes."""
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    states = []
    while len(states) < n:
        action, _ = model.predict(obs, deterministic=False)
        obs, _, terminated, truncated, _ = env.step(action)
        states.append(obs)
        if terminated or truncated:
            obs, _ = env.reset()
    return np.array(states, dtype=np.float32)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=20_000)
    args = parser.parse_args()
    th.set_num_threads(1)
    lines = [
        "# Equivariance errors",
        "",
        f"Command: `python benchmarks/equivariance.py --timesteps {args.timesteps}`. Seed metrics 4.3 and 4.4: mean over "
        "all group elements and 1,000 states visited by the trained policy of |pi(F_g s) - G_g pi(s)| (action "
        "probabilities; Gaussian mean and std) and |V(F_g s) - V(s)|. SB3 default hyperparameters, seed 0.",
        "",
        "| algo | env | policy | policy error at init | policy error trained | value error at init | value error trained |",
        "|---|---|---|---|---|---|---|",
    ]
    for algo in (PPO, A2C):
        for env_id in ("CartPole-v1", "InvertedPendulum-v5"):
            for policy in ("EquivMlpPolicy", "MlpPolicy"):
                model = algo(policy, env_id, seed=0)
                states_init = visited_states(env_id, model)
                init = policy_equivariance_error(model, states_init), value_invariance_error(model, states_init)
                model.learn(args.timesteps)
                states = visited_states(env_id, model)
                trained = policy_equivariance_error(model, states), value_invariance_error(model, states)
                cells = [algo.__name__, env_id, policy] + [f"{v:.1e}" for v in (init[0], trained[0], init[1], trained[1])]
                lines.append("| " + " | ".join(cells) + " |")
                print(lines[-1], flush=True)
    RESULTS.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

"""
Equivariance and invariance errors, equivariant against plain ``MlpPolicy``, at initialisation and after training:
PPO and A2C on CartPole-v1 and InvertedPendulum-v5, and TD3, DDPG, SAC and TQC on InvertedPendulum-v5 (actor and Q).
Writes ``benchmarks/results/equivariance.md``.

    python benchmarks/equivariance.py [--timesteps 20000] [--off-policy-timesteps 5000]
"""

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from sb3_contrib import TQC
from stable_baselines3 import A2C, DDPG, PPO, SAC, TD3

import sb3_equivariant  # noqa: F401
from sb3_equivariant.metrics import policy_equivariance_error, q_invariance_error, value_invariance_error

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
    parser.add_argument("--off-policy-timesteps", type=int, default=5_000)
    args = parser.parse_args()
    th.set_num_threads(1)
    lines = [
        "# Equivariance errors",
        "",
        f"Command: `python benchmarks/equivariance.py --timesteps {args.timesteps} --off-policy-timesteps "
        f"{args.off_policy_timesteps}`. Policy and value errors: mean over "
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
    lines += [
        "",
        f"Off-policy, InvertedPendulum-v5, {args.off_policy_timesteps} steps (`learning_starts=1000`, net_arch (64, 64)): "
        "actor error on the deterministic action (and std for SAC/TQC), |Q(F_g s, G_g a) - Q(s, a)| over every critic "
        "and quantile, with actions uniform in [-1, 1] (the critics' scaled action space).",
        "",
        "| algo | policy | actor error at init | actor error trained | Q error at init | Q error trained |",
        "|---|---|---|---|---|---|",
    ]
    for algo in (TD3, DDPG, SAC, TQC):
        for policy in ("EquivMlpPolicy", "MlpPolicy"):
            model = algo(policy, "InvertedPendulum-v5", learning_starts=1000, policy_kwargs=dict(net_arch=[64, 64]), seed=0)
            states = visited_states("InvertedPendulum-v5", model)
            actions = np.random.default_rng(0).uniform(-1, 1, size=(len(states), 1)).astype(np.float32)
            init = policy_equivariance_error(model, states), q_invariance_error(model, states, actions)
            model.learn(args.off_policy_timesteps)
            states = visited_states("InvertedPendulum-v5", model)
            trained = policy_equivariance_error(model, states), q_invariance_error(model, states, actions)
            cells = [algo.__name__, policy] + [f"{v:.1e}" for v in (init[0], trained[0], init[1], trained[1])]
            lines.append("| " + " | ".join(cells) + " |")
            print(lines[-1], flush=True)
    RESULTS.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

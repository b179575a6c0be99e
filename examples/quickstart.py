"""
Train PPO with an exactly equivariant policy on CartPole-v1 and measure how equivariant it and a plain policy are.

    python examples/quickstart.py
"""

import numpy as np
from stable_baselines3 import PPO

import sb3_equivariant  # noqa: F401  (registers "EquivMlpPolicy")
from sb3_equivariant.metrics import policy_equivariance_error, value_invariance_error

if __name__ == "__main__":
    states = np.random.default_rng(0).normal(size=(1000, 4)).astype(np.float32)
    for policy in ("EquivMlpPolicy", "MlpPolicy"):
        model = PPO(policy, "CartPole-v1", seed=0).learn(20_000)
        print(
            f"{policy:>15}: policy equivariance error {policy_equivariance_error(model, states):.1e}, "
            f"value invariance error {value_invariance_error(model, states):.1e}"
        )

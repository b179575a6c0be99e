"""
Writes the model files in this folder and the actions and values they gave when written: small models of each kind of
basis (signed permutations with signs, rotations by 45 degrees, permutations of discrete actions), trained briefly so
that their weights are not the initial ones. The files were written by the implementation that built every basis
from a dense projector (commit 2b173c5); ``test_saved_models.py`` checks that today's code loads them and predicts
the same.

    python tests/data/saved_models/make.py
"""

from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import PPO, SAC

import sb3_equivariant  # noqa: F401

HERE = Path(__file__).resolve().parent
MODELS = {
    "ppo-Walker2d-v5": lambda: PPO(
        "EquivMlpPolicy", "Walker2d-v5", n_steps=64, batch_size=32, n_epochs=2, seed=0, policy_kwargs=dict(net_arch=[32, 32])
    ),
    "sac-Reacher-v5-C8": lambda: SAC(
        "EquivMlpPolicy",
        "Reacher-v5",
        learning_starts=32,
        batch_size=32,
        seed=0,
        policy_kwargs=dict(net_arch=[16, 16], group="Reacher-v5/C8"),
    ),
    "ppo-CartPole-v1": lambda: PPO(
        "EquivMlpPolicy", "CartPole-v1", n_steps=64, batch_size=32, n_epochs=2, seed=0, policy_kwargs=dict(net_arch=[16, 16])
    ),
}


def outputs(model, obs: np.ndarray) -> dict[str, np.ndarray]:
    """Deterministic actions, and the values (PPO) or first Q-values of those actions (SAC)."""
    actions, _ = model.predict(obs, deterministic=True)
    with th.no_grad():
        obs_t = th.as_tensor(obs)
        if isinstance(model, PPO):
            values = model.policy.predict_values(obs_t).numpy()
        else:
            values = model.critic(obs_t, th.as_tensor(model.policy.scale_action(actions)))[0].numpy()
    return {"actions": np.asarray(actions), "values": values}


def main() -> None:
    th.manual_seed(0)
    for name, make in MODELS.items():
        model = make()
        model.learn(128)
        model.save(HERE / f"{name}.zip")
        space = gym.make(model.env.envs[0].spec.id).observation_space
        obs = np.random.default_rng(0).normal(size=(16, *space.shape)).astype(np.float32)
        np.savez(HERE / f"{name}.npz", obs=obs, **outputs(model, obs))


if __name__ == "__main__":
    main()

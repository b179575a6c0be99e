"""Helpers for policy tests: exact equivariance of SB3 actor-critic models, and fixed predictions for round trips."""

import numpy as np
import torch as th
from sb3_contrib import TQC, TRPO
from stable_baselines3 import A2C, DDPG, PPO, SAC, TD3
from stable_baselines3.common.distributions import CategoricalDistribution

#: One small equivariant model per algorithm: (class, env id, keyword arguments)


def distribution_parameters(policy, obs: np.ndarray) -> list[th.Tensor]:
    obs_tensor = policy.obs_to_tensor(obs)[0]
    dist = policy.get_distribution(obs_tensor)
    if isinstance(dist, CategoricalDistribution):
        return [dist.distribution.logits - dist.distribution.logits.mean(-1, keepdim=True)]
    return [dist.distribution.mean, dist.distribution.stddev]


def assert_actor_critic_exact(model, obs: np.ndarray) -> None:
    """pi(F s) = G pi(s) (logits, mean, std) and V(F s) = V(s) within 1e-5 * (1 + max |output|)."""
    policy, spec = model.policy, model.policy.group_spec
    with th.no_grad():
        params = distribution_parameters(policy, obs)
        values = policy.predict_values(policy.obs_to_tensor(obs)[0])
        for g in range(spec.order):
            obs_g = spec.transform_obs(g, obs)
            reps = [spec.action.matrices[g], spec.abs_action.matrices[g]]
            for got, ref, rep in zip(distribution_parameters(policy, obs_g), params, reps):
                expected = ref @ th.tensor(rep, dtype=th.float32).T
                assert (got - expected).abs().max().item() <= 1e-5 * (1 + expected.abs().max().item())
            got_v = policy.predict_values(policy.obs_to_tensor(obs_g)[0])
            assert (got_v - values).abs().max().item() <= 1e-5 * (1 + values.abs().max().item())
        assert values.abs().max().item() > 0 or params[0].abs().max().item() > 0


def predictions(model, obs: np.ndarray) -> dict[str, np.ndarray]:
    """Everything a round trip must preserve bitwise: deterministic actions, distribution parameters, values."""
    policy = model.policy
    with th.no_grad():
        params = distribution_parameters(policy, obs)
        values = policy.predict_values(policy.obs_to_tensor(obs)[0])
    out = {f"param{i}": p.numpy() for i, p in enumerate(params)}
    out["values"] = values.numpy()
    out["actions"] = model.predict(obs, deterministic=True)[0]
    return out


ALGOS = {
    "PPO": (PPO, "CartPole-v1", {}),
    "A2C": (A2C, "InvertedPendulum-v5", {}),
    "TD3": (TD3, "InvertedPendulum-v5", {"learning_starts": 0}),
    "DDPG": (DDPG, "InvertedPendulum-v5", {"learning_starts": 0}),
    "SAC": (SAC, "InvertedPendulum-v5", {"learning_starts": 0}),
    "TQC": (TQC, "InvertedPendulum-v5", {"learning_starts": 0, "policy_kwargs": {"n_quantiles": 5}}),
    "TRPO": (TRPO, "Pendulum-v1", {"n_steps": 64, "batch_size": 32}),
}


def make(name: str, **extra):
    algo, env_id, kwargs = ALGOS[name]
    policy_kwargs = {"net_arch": [16, 16], **kwargs.get("policy_kwargs", {}), **extra.pop("policy_kwargs", {})}
    return algo(
        "EquivMlpPolicy",
        env_id,
        seed=0,
        policy_kwargs=policy_kwargs,
        **{k: v for k, v in kwargs.items() if k != "policy_kwargs"},
        **extra,
    )

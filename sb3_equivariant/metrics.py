"""Equivariance and invariance errors of any SB3 actor-critic model, plain ``MlpPolicy`` ones included."""

from __future__ import annotations

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.distributions import CategoricalDistribution, DiagGaussianDistribution

from sb3_equivariant.groups import GroupSpec, get_group, resolve_group


def model_group(model: BaseAlgorithm, group: str | GroupSpec | None = None) -> GroupSpec:
    """
    The group to measure a model against: ``group`` if given, else the policy's own, else the env id's registered one.

    :param model: An SB3 model
    :param group: Registry name or ``GroupSpec`` (optional)
    """
    if group is not None:
        return resolve_group(group)
    spec = getattr(model.policy, "group_spec", None)
    if spec is not None:
        return spec
    env_spec = model.env.get_attr("spec", indices=[0])[0] if model.env is not None else None
    if env_spec is None:
        raise ValueError("cannot tell which group to measure against: pass group=... (a registry name or GroupSpec)")
    return get_group(env_spec.id)


def _distribution_parameters(model: BaseAlgorithm, obs: np.ndarray) -> list[th.Tensor]:
    obs_tensor, _ = model.policy.obs_to_tensor(obs)
    distribution = model.policy.get_distribution(obs_tensor)
    if isinstance(distribution, CategoricalDistribution):
        return [distribution.distribution.probs]
    if isinstance(distribution, DiagGaussianDistribution):
        return [distribution.distribution.mean, distribution.distribution.stddev]
    raise ValueError(f"policy_equivariance_error supports Categorical and diagonal Gaussian policies, not {distribution}")


def policy_equivariance_error(model: BaseAlgorithm, obs: np.ndarray, group: str | GroupSpec | None = None) -> float:
    """
    Mean over group elements, states and entries of ``|pi(F_g s) - G_g pi(s)|`` on the distribution's parameters
    (action probabilities; Gaussian mean, and standard deviation transformed by ``abs(G)``). Seed metric 4.3.

    :param model: An SB3 actor-critic model (PPO, A2C), equivariant or plain
    :param obs: Observations as the policy receives them, shape (n, obs_dim)
    :param group: Group to measure against (default: see ``model_group``)
    """
    spec = model_group(model, group)
    obs = np.asarray(obs, dtype=np.float32).reshape(-1, spec.obs_dim)
    errors = []
    with th.no_grad():
        reference = _distribution_parameters(model, obs)
        for g in range(spec.order):
            transformed = _distribution_parameters(model, spec.transform_obs(g, obs))
            reps = [spec.action.matrices[g], spec.abs_action.matrices[g]]
            for params, expected, rep in zip(transformed, reference, reps):
                rep_t = th.tensor(rep, dtype=expected.dtype, device=expected.device)
                errors.append((params - expected @ rep_t.T).abs().mean().item())
    return float(np.mean(errors))


def value_invariance_error(model: BaseAlgorithm, obs: np.ndarray, group: str | GroupSpec | None = None) -> float:
    """
    Mean over group elements and states of ``|V(F_g s) - V(s)|``. Seed metric 4.4 for V.

    :param model: An SB3 actor-critic model (PPO, A2C), equivariant or plain
    :param obs: Observations as the policy receives them, shape (n, obs_dim)
    :param group: Group to measure against (default: see ``model_group``)
    """
    spec = model_group(model, group)
    obs = np.asarray(obs, dtype=np.float32).reshape(-1, spec.obs_dim)
    policy = model.policy
    errors = []
    with th.no_grad():
        reference = policy.predict_values(policy.obs_to_tensor(obs)[0])
        for g in range(spec.order):
            values = policy.predict_values(policy.obs_to_tensor(spec.transform_obs(g, obs))[0])
            errors.append((values - reference).abs().mean().item())
    return float(np.mean(errors))

"""
``"EquivMlpPolicy"`` for sb3-contrib's MaskablePPO: the networks and heads of PPO's ``EquivMlpPolicy`` in
``MaskableActorCriticPolicy``. The logits permute with the actions, ``logits(F_g s) = P_g logits(s)``, and a mask
only replaces logits by a constant, so for every mask ``m`` the masked distribution permutes too,
``pi(. | F_g s, P_g m) = P_g pi(. | s, m)``; the value is invariant. Exact in the env when its masks commute with the
group, ``mask(S_g s) = P_g mask(s)`` (``check_symmetry`` checks it; constructing the policy warns when it does not).
Importing it needs sb3-contrib.
"""

from __future__ import annotations

import warnings
from typing import Any, cast

import gymnasium as gym
import torch as th
from gymnasium import spaces
from sb3_contrib import MaskablePPO
from sb3_contrib.common.maskable.distributions import MaskableDistribution
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper
from torch import nn

from sb3_equivariant.algorithms import register_policies
from sb3_equivariant.construction import constructing_algorithm, observe_setup
from sb3_equivariant.groups import GroupLike, GroupSpec, Symmetry
from sb3_equivariant.groups.check import action_mask_failure
from sb3_equivariant.policies.actor_critic import EquivActorCriticNetworks, EquivMlpExtractor

# MaskablePPO builds its policy in a _setup_model of its own, which does not call OnPolicyAlgorithm's
observe_setup(MaskablePPO)

#: States sampled to check, when the policy is built, that the env's action masks commute with the group
MASK_CHECK_STATES = 20


class EquivMaskableActorCriticPolicy(EquivActorCriticNetworks, MaskableActorCriticPolicy):
    """
    MaskablePPO's ``MlpPolicy``, exactly equivariant: the logits of ``Discrete`` actions permute with ``P_g`` (masked
    or not) and the value is invariant. Takes ``MlpPolicy``'s arguments plus ``group``; ``net_arch`` counts hidden
    units (a multiple of the group order). Finite groups only: a continuous rotation does not permute a finite set of
    actions.

    :param group: Registry name or ``GroupSpec``; default: the group registered for the algorithm's env id
    """

    rotations = False
    # sb3-contrib infers mlp_extractor as its MlpExtractor; its policy only calls forward, forward_actor and
    # forward_critic, and reads latent_dim_pi and latent_dim_vf, which EquivMlpExtractor has
    mlp_extractor: EquivMlpExtractor  # type: ignore[assignment]

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.Tanh,
        ortho_init: bool = True,
        features_extractor_class: type = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        share_features_extractor: bool = True,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        group: GroupLike | None = None,
    ) -> None:
        record, spec = self._find_group(group, observation_space, action_space, False, features_extractor_class)
        if not isinstance(action_space, spaces.Discrete):
            raise ValueError(f"MaskablePPO's EquivMlpPolicy takes Discrete actions, not {action_space}")
        warn_uncommuting_masks(spec)
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            ortho_init=ortho_init,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            share_features_extractor=share_features_extractor,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )
        self._keep_group(record, spec)

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor) -> MaskableDistribution:
        # the equivariant logits in this class's distribution, a MaskableCategoricalDistribution
        return cast(MaskableDistribution, super()._get_action_dist_from_latent(latent_pi))


def _first_env(venv: Any) -> gym.Env | None:
    """The first gymnasium env of a vectorised env made in this process (``None`` for any other)."""
    while isinstance(venv, VecEnvWrapper):
        venv = venv.venv
    return venv.envs[0] if isinstance(venv, DummyVecEnv) and venv.envs else None


def warn_uncommuting_masks(spec: Symmetry) -> None:
    """
    Warn, in one line, when the action masks of the env of the algorithm being built do not commute with the group
    (checked on ``MASK_CHECK_STATES`` sampled states of a fresh copy of the env, made from its spec); nothing when
    there is no such env, it has no masks, or the group has no simulator-state matrices to mirror its states with.

    :param spec: The policy's group
    """
    algorithm = constructing_algorithm()
    env = _first_env(getattr(algorithm, "env", None))
    env_spec = None if env is None else env.unwrapped.spec
    if env_spec is None or not isinstance(spec, GroupSpec) or spec.simulator is None:
        return
    copy = gym.make(env_spec.id, **env_spec.kwargs)
    try:
        failure = action_mask_failure(copy, spec, MASK_CHECK_STATES)
    finally:
        copy.close()
    if failure:
        warnings.warn(f"{env_spec.id}, group '{spec.name}': {failure}; the masked policy cannot be equivariant", stacklevel=3)


register_policies("sb3_contrib")  # when this module's import is what imported sb3-contrib, the names are added here

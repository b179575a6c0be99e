"""``EquivActorCriticPolicy``: SB3's ``ActorCriticPolicy`` (PPO, A2C) with an equivariant actor and invariant critic."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import CategoricalDistribution, DiagGaussianDistribution, Distribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from sb3_equivariant.construction import keep_group_record, record_of
from sb3_equivariant.groups import GroupSpec
from sb3_equivariant.nn import EquivariantLinear, EquivariantMLP
from sb3_equivariant.policies.common import reject_unsupported, resolve_policy_group


class EquivMlpExtractor(nn.Module):
    """
    Equivariant counterpart of SB3's ``MlpExtractor``: separate policy and value networks whose latent features are
    channels of the regular representation (or the observation itself when there are no hidden layers).

    :param group: The symmetry group
    :param net_arch: Hidden units, a list (same for both networks) or ``dict(pi=[...], vf=[...])``
    :param activation_fn: Point-wise activation class
    :param hidden_gain: Initialisation gain of the hidden layers (``None``: PyTorch's default init)
    """

    def __init__(
        self,
        group: GroupSpec,
        net_arch: list[int] | dict[str, list[int]],
        activation_fn: type[nn.Module],
        hidden_gain: float | None,
    ) -> None:
        super().__init__()
        pi_units, vf_units = (
            (net_arch.get("pi", []), net_arch.get("vf", [])) if isinstance(net_arch, dict) else (net_arch, net_arch)
        )
        self.policy_net = EquivariantMLP(group.obs, list(pi_units), activation_fn=activation_fn, hidden_gain=hidden_gain)
        self.value_net = EquivariantMLP(group.obs, list(vf_units), activation_fn=activation_fn, hidden_gain=hidden_gain)
        self.latent_dim_pi = self.policy_net.out_features
        self.latent_dim_vf = self.value_net.out_features

    def forward(self, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        return self.policy_net(features)

    def forward_critic(self, features: th.Tensor) -> th.Tensor:
        return self.value_net(features)


class EquivActorCriticPolicy(ActorCriticPolicy):
    """
    Actor-critic policy for PPO and A2C that is exactly equivariant to a symmetry group of the env.

    ``Discrete`` actions: the logits permute with ``G_g``. ``Box`` actions: the Gaussian mean is equivariant and the
    state-independent ``log_std`` is shared by action dimensions that ``G`` permutes. The value is invariant.
    Takes ``MlpPolicy``'s arguments; ``net_arch`` counts hidden units (a multiple of the group order).

    :param group: Registry name or ``GroupSpec``; default: the group registered for the algorithm's env id
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.Tanh,
        ortho_init: bool = True,
        use_sde: bool = False,
        log_std_init: float = 0.0,
        full_std: bool = True,
        use_expln: bool = False,
        squash_output: bool = False,
        features_extractor_class: type = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        share_features_extractor: bool = True,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        group: str | GroupSpec | None = None,
    ) -> None:
        reject_unsupported(use_sde, features_extractor_class)
        self.group, self.group_spec = resolve_policy_group(group, observation_space, action_space)
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            ortho_init=ortho_init,
            use_sde=use_sde,
            log_std_init=log_std_init,
            full_std=full_std,
            use_expln=use_expln,
            squash_output=squash_output,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            share_features_extractor=share_features_extractor,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )
        keep_group_record(self, self.group, self.group_spec)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(group=record_of(self.group, self.group_spec))
        return data

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = EquivMlpExtractor(
            self.group_spec, self.net_arch, self.activation_fn, hidden_gain=np.sqrt(2) if self.ortho_init else None
        )

    def _build(self, lr_schedule: Schedule) -> None:
        """
        Create the equivariant networks and the optimizer; gains follow SB3's orthogonal init when ``ortho_init``.

        :param lr_schedule: Learning rate schedule
        """
        self._build_mlp_extractor()
        spec, extractor = self.group_spec, self.mlp_extractor
        vf = extractor.value_net
        self.action_net = self._make_action_net()
        self.value_net = EquivariantLinear(vf.out_rep, spec.trivial, vf.out_channels, 1, gain=1.0 if self.ortho_init else None)
        if isinstance(self.action_dist, DiagGaussianDistribution):
            orbits = spec.action.orbits()
            self.log_std = nn.Parameter(th.full((int(orbits.max()) + 1,), float(self.log_std_init)))
            self.register_buffer("log_std_index", th.as_tensor(orbits, dtype=th.long), persistent=False)
        elif not isinstance(self.action_dist, CategoricalDistribution):
            raise ValueError(f"EquivMlpPolicy supports Box and Discrete actions, not {self.action_space}")
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]

    def _make_action_net(self) -> nn.Module:
        """The head from the actor's latent features to the action mean or the logits."""
        pi = self.mlp_extractor.policy_net
        return EquivariantLinear(
            pi.out_rep, self.group_spec.action, pi.out_channels, 1, gain=0.01 if self.ortho_init else None
        )

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor) -> Distribution:
        mean_actions = self.action_net(latent_pi)
        if isinstance(self.action_dist, DiagGaussianDistribution):
            return self.action_dist.proba_distribution(mean_actions, self.log_std[self.log_std_index])
        return self.action_dist.proba_distribution(action_logits=mean_actions)

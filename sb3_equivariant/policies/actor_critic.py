"""``EquivActorCriticPolicy``: SB3's ``ActorCriticPolicy`` (PPO, A2C) with an equivariant actor and invariant critic."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial
from typing import Any, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import DiagGaussianDistribution, Distribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from sb3_equivariant.groups import GroupLike, GroupRecord, GroupSpec, Representation, Symmetry
from sb3_equivariant.nn import CanonicalFrame, EquivariantLinear, EquivariantMLP, FramedHead
from sb3_equivariant.policies.bases import ActorCriticBase
from sb3_equivariant.policies.common import (
    GroupPolicy,
    canonical_frame,
    feature_inputs,
    group_features,
    policy_group,
    reject_unsupported,
)


class EquivMlpExtractor(nn.Module):
    """
    Equivariant counterpart of SB3's ``MlpExtractor``: separate policy and value networks whose latent features are
    channels of the regular representation (or the observation itself when there are no hidden layers). With a
    canonical ``frame`` (a rotation group) both networks run on canonical observations, and the actor's latent
    features end with the frame's ``(cos phi, sin phi)`` for the head that turns the actions back.

    :param group: The symmetry group of the networks (on canonical observations, with a frame)
    :param net_arch: Hidden units, a list (same for both networks) or ``dict(pi=[...], vf=[...])``
    :param activation_fn: Point-wise activation class
    :param hidden_gain: Initialisation gain of the hidden layers (``None``: PyTorch's default init)
    :param frame: The canonical frame of a rotation group, or ``None``
    :param inputs: The representation of the networks' input and its copies (default: the observation's, once)
    """

    def __init__(
        self,
        group: GroupSpec,
        net_arch: list[int] | dict[str, list[int]],
        activation_fn: type[nn.Module],
        hidden_gain: float | None,
        frame: CanonicalFrame | None = None,
        inputs: tuple[Representation, int] | None = None,
    ) -> None:
        super().__init__()
        self.frame = frame
        pi_units, vf_units = (
            (net_arch.get("pi", []), net_arch.get("vf", [])) if isinstance(net_arch, dict) else (net_arch, net_arch)
        )
        rep_in, channels = inputs or (group.obs, 1)
        self.policy_net, self.value_net = (
            EquivariantMLP(rep_in, list(units), activation_fn=activation_fn, in_channels=channels, hidden_gain=hidden_gain)
            for units in (pi_units, vf_units)
        )
        self.latent_dim_pi = self.policy_net.out_features + (2 if frame is not None else 0)
        self.latent_dim_vf = self.value_net.out_features

    def forward(self, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        if self.frame is None:
            return self.policy_net(features), self.value_net(features)
        canonical, cos, sin = self.frame(features)
        return th.cat([self.policy_net(canonical), cos, sin], dim=-1), self.value_net(canonical)

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        """The policy network's latent features (with a frame, followed by its ``(cos phi, sin phi)``)."""
        if self.frame is None:
            return self.policy_net(features)
        canonical, cos, sin = self.frame(features)
        return th.cat([self.policy_net(canonical), cos, sin], dim=-1)

    def forward_critic(self, features: th.Tensor) -> th.Tensor:
        """The value network's latent features (of the canonical observation, with a frame)."""
        return self.value_net(features if self.frame is None else self.frame(features)[0])


class EquivActorCriticNetworks(GroupPolicy, ActorCriticBase):
    """
    The equivariant networks and heads of an actor-critic policy, for the SB3 class it is mixed into (SB3's
    ``ActorCriticPolicy``, sb3-contrib's ``MaskableActorCriticPolicy``): ``EquivMlpExtractor``, an equivariant head to
    the action mean or the logits (turned back with a rotation group's frame), an invariant value head, and for
    ``Box`` actions a ``log_std`` shared by the action dimensions the group permutes.
    """

    #: Whether the policy takes continuous rotation groups
    rotations = True
    #: The policy's name in SB3's ``policy_aliases``, for messages
    alias = "EquivMlpPolicy"

    log_std_index: th.Tensor

    @property
    def _extractor(self) -> EquivMlpExtractor:
        """The ``EquivMlpExtractor`` the policy builds as its ``mlp_extractor``."""
        return cast(EquivMlpExtractor, self.mlp_extractor)

    def _find_group(
        self,
        group: GroupLike | None,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        use_sde: bool,
        features_extractor_class: type,
    ) -> tuple[GroupRecord, Symmetry]:
        """
        Refuse options that break equivariance and find the group (see ``policy_group``), which the networks are built
        from in the SB3 class's ``__init__``: call it first.
        """
        reject_unsupported(use_sde, features_extractor_class, self.observation_kind)
        record, spec = policy_group(
            group, observation_space, action_space, who=self.alias, rotations=self.rotations, kind=self.observation_kind
        )
        self.group_record, self.group_spec = record, spec
        return record, spec

    @property
    def network_group(self) -> GroupSpec:
        """The finite group the networks are equivariant to (a rotation group's on canonical observations)."""
        return self.group_spec.network_group

    def _build_mlp_extractor(self) -> None:
        # SB3 types mlp_extractor as its MlpExtractor; its policies only call forward, forward_actor and forward_critic,
        # and read latent_dim_pi and latent_dim_vf, which EquivMlpExtractor has
        self.mlp_extractor = EquivMlpExtractor(  # type: ignore[assignment]
            self.network_group,
            self.net_arch,
            self.activation_fn,
            hidden_gain=np.sqrt(2) if self.ortho_init else None,
            frame=canonical_frame(self.group_spec),
            inputs=feature_inputs(self.network_group, self.features_dim),
        )

    def _build(self, lr_schedule: Schedule) -> None:
        """
        Create the equivariant networks and the optimizer; gains follow SB3's orthogonal init when ``ortho_init``.

        :param lr_schedule: Learning rate schedule
        """
        self._build_mlp_extractor()
        if self.ortho_init:  # the image features extractor's convolutions, as SB3 initialises its own
            extractors = dict.fromkeys([self.features_extractor, self.pi_features_extractor, self.vf_features_extractor])
            for module in extractors:  # each once, in this order (a set's order would change the seeded weights)
                module.apply(partial(self.init_weights, gain=np.sqrt(2)))
        spec, extractor = self.network_group, self._extractor
        vf = extractor.value_net
        self.action_net = self._make_action_net()
        # SB3 infers ActorCriticPolicy.value_net as nn.Linear from its own head; its policies only call it
        self.value_net = EquivariantLinear(  # type: ignore[assignment]
            vf.out_rep, spec.trivial, vf.out_channels, 1, gain=1.0 if self.ortho_init else None
        )
        if isinstance(self.action_dist, DiagGaussianDistribution):
            orbits = _joined(spec.action.orbits(), self.group_spec.action_pairs)
            self.log_std = nn.Parameter(th.full((int(orbits.max()) + 1,), float(self.log_std_init)))
            self.register_buffer("log_std_index", th.as_tensor(orbits, dtype=th.long), persistent=False)
        elif not isinstance(self.action_space, spaces.Discrete):
            raise ValueError(f"EquivMlpPolicy supports Box and Discrete actions, not {self.action_space}")
        # SB3 types optimizer_class as type[Optimizer], whose constructor takes no lr; every torch optimizer takes one
        optimizer_class: Callable[..., th.optim.Optimizer] = self.optimizer_class
        self.optimizer = optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    def _make_action_net(self) -> nn.Module:
        """The head from the actor's latent features to the action mean or the logits (turned back, with a frame)."""
        pi = self._extractor.policy_net
        head = EquivariantLinear(
            pi.out_rep, self.network_group.action, pi.out_channels, 1, gain=0.01 if self.ortho_init else None
        )
        if self._extractor.frame is None:
            return head
        return FramedHead(head, self.group_spec.action_pairs, self.network_group.action_dim)

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor) -> Distribution:
        mean_actions = self.action_net(latent_pi)
        if isinstance(self.action_dist, DiagGaussianDistribution):
            log_std = th.index_select(self.log_std, 0, self.log_std_index)  # cheaper than indexing, both ways
            return self.action_dist.proba_distribution(mean_actions, log_std)
        return self.action_dist.proba_distribution(action_logits=mean_actions)


class EquivActorCriticPolicy(EquivActorCriticNetworks, ActorCriticPolicy):
    """
    Actor-critic policy for PPO and A2C that is exactly equivariant to a symmetry group of the env.

    ``Discrete`` actions: the logits permute with ``G_g``. ``Box`` actions: the Gaussian mean is equivariant and the
    state-independent ``log_std`` is shared by action dimensions that ``G`` permutes. The value is invariant.
    Takes ``MlpPolicy``'s arguments; ``net_arch`` counts hidden units (a multiple of the group order).

    With a rotation group (``RotationSpec``: SO(2), O(2)) the networks run on canonical observations (plain ones for
    SO(2), mirror-equivariant ones for O(2)) and the mean's rotating pairs are turned back, which makes the policy
    exact at every angle; the two entries of a rotating action pair share one ``log_std``.

    :param group: Registry name, ``GroupSpec`` or ``RotationSpec``; default: the group registered for the
        algorithm's env id
    :param kwargs: Further arguments of the SB3 class the policy extends (a recurrent policy's LSTM options)
    """

    # SB3 infers ActorCriticPolicy.mlp_extractor as its MlpExtractor; its policies only call forward, forward_actor and
    # forward_critic, and read latent_dim_pi and latent_dim_vf, which EquivMlpExtractor has
    mlp_extractor: EquivMlpExtractor  # type: ignore[assignment]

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
        features_extractor_class: type | None = None,
        features_extractor_kwargs: dict[str, Any] | None = None,
        share_features_extractor: bool = True,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        group: GroupLike | None = None,
        **kwargs: Any,
    ) -> None:
        features_extractor_class = features_extractor_class or self.default_extractor
        record, spec = self._find_group(group, observation_space, action_space, use_sde, features_extractor_class)
        features_extractor_class, features_extractor_kwargs = group_features(
            spec, features_extractor_class, features_extractor_kwargs
        )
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
            **kwargs,
        )
        self._keep_group(record, spec)


def _joined(orbits: np.ndarray, pairs: Sequence[tuple[int, int]]) -> np.ndarray:
    """Orbit labels with the two entries of each pair in one orbit, numbered 0, 1, ... in order of first appearance."""
    label = orbits.copy()
    for x, y in pairs:
        a, b = label[x], label[y]
        label[label == max(a, b)] = min(a, b)
    return np.unique(label, return_inverse=True)[1]


class EquivMultiInputActorCriticPolicy(EquivActorCriticPolicy):
    """
    ``EquivActorCriticPolicy`` for ``Dict`` observations (``MultiInputPolicy``'s counterpart): the group acts on each
    ``Box`` key (``GroupSpec`` built key by key), and ``KeyConcatExtractor`` concatenates the keys in its order.
    """

    observation_kind = "dict"
    alias = "EquivMultiInputPolicy"

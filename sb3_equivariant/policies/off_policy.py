"""
Equivariant policies for SB3's off-policy algorithms: TD3 and DDPG (``TD3Policy``) and SAC (``SACPolicy``); sb3-contrib's
TQC builds on the same parts in ``tqc.py``. Actors are equivariant; every critic Q(s, a) is invariant with input
representation ``F (+) G``. With a rotation group the networks run in the canonical frame of the observation
(``nn.CanonicalFrame``): critics see the canonical observation and the action turned into that frame, and actors'
actions are turned back. SB3's own actor and critic classes are kept (so every method they offer keeps working);
only their networks are replaced by equivariant ones.
"""

from __future__ import annotations

from typing import Any

import torch as th
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.sac import policies as sac_policies
from stable_baselines3.td3 import policies as td3_policies
from torch import nn

from sb3_equivariant.groups import GroupLike, Representation, Symmetry, resolve_group
from sb3_equivariant.nn import EquivariantMLP, FramedNetwork, PairTurn, set_weight_cache, share_frames, skipped_draws
from sb3_equivariant.policies.bases import CriticBase, OffPolicyBase, PolicyBase, SquashedGaussianActorBase
from sb3_equivariant.policies.common import (
    GroupPolicy,
    canonical_frame,
    feature_inputs,
    group_features,
    policy_group,
    reject_unsupported,
)


class _GroupActor(PolicyBase):
    """An actor built for a group (a ``GroupSpec`` or its record), which its own save file keeps as a record."""

    group_spec: Symmetry

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "group": self.group_spec.to_record()}


class EquivTD3Actor(_GroupActor, td3_policies.Actor):
    """
    TD3's deterministic actor with ``mu = tanh(equivariant MLP)``: tanh commutes with signed permutations. With a
    rotation group, ``mu`` runs in the observation's canonical frame and its action is turned back.

    :param group: The symmetry group (or its record)
    """

    def __init__(self, *args, group: GroupLike, **kwargs) -> None:
        with skipped_draws() as skipped:  # SB3's mu, replaced below
            super().__init__(*args, **kwargs)
        self.group_spec = resolve_group(group)
        inner = self.group_spec.network_group
        rep, copies = feature_inputs(inner, self.features_extractor.features_dim)
        self.mu = nn.Sequential(
            EquivariantMLP(rep, self.net_arch, inner.action, self.activation_fn, in_channels=copies), nn.Tanh()
        )
        frame = canonical_frame(self.group_spec)
        if frame is not None:
            # SB3 infers the TD3 actor's mu as nn.Sequential from its own network; TD3 only calls it
            self.mu = FramedNetwork(self.mu, frame, self.group_spec.action_pairs, inner.action_dim)  # type: ignore[assignment]
        skipped.check_replaced(self)


class _EquivSquashedGaussianActor(_GroupActor, SquashedGaussianActorBase):
    """
    SAC/TQC actor as one equivariant network ``net`` from the observation to (mean, log-std): the mean transforms
    with ``G``, the log-std with ``abs(G)`` (a permutation, so SB3's clamping commutes with it), and the tanh squashing
    commutes with ``G``. One network instead of SB3's ``latent_pi``, ``mu`` and ``log_std`` (which are removed) means
    one weight assembly per training pass.

    With a rotation group, ``net`` runs on the canonical observation: the mean and log-std are those of the action in
    the observation's frame, and sampled (squashed) actions are turned back out of it, which moves the whole
    distribution with the rotation and leaves the log-probability as it is (a rotation keeps volumes).
    """

    def __init__(self, *args, group: GroupLike, **kwargs) -> None:
        with skipped_draws() as skipped:  # SB3's networks, removed below
            super().__init__(*args, **kwargs)
        self.group_spec = resolve_group(group)
        inner = self.group_spec.network_group
        del self.latent_pi, self.mu, self.log_std
        heads = inner.action.direct_sum(inner.abs_action)
        rep, copies = feature_inputs(inner, self.features_extractor.features_dim)
        self.net: nn.Module = self._network(rep.copies(copies), self.net_arch, heads, self.activation_fn)
        self.frame = canonical_frame(self.group_spec)
        self.turn = PairTurn(self.group_spec.action_pairs, inner.action_dim)
        skipped.check_replaced(self)

    def _network(
        self, rep_in: Representation, net_arch: list[int], rep_out: Representation, activation_fn: type[nn.Module]
    ) -> nn.Module:
        """The equivariant network from ``rep_in`` to ``rep_out`` the actor runs."""
        return EquivariantMLP(rep_in, net_arch, rep_out, activation_fn)

    def get_action_dist_params(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor, dict[str, th.Tensor]]:
        features = self.extract_features(obs, self.features_extractor)
        if self.frame is not None:
            features = self.frame(features)[0]
        mean_actions, log_std = self.net(features).chunk(2, dim=-1)
        return mean_actions, th.clamp(log_std, sac_policies.LOG_STD_MIN, sac_policies.LOG_STD_MAX), {}

    def _turned_back(self, actions: th.Tensor, obs: PyTorchObs) -> th.Tensor:
        """Actions drawn in the observation's canonical frame, in the env's frame."""
        if self.frame is None or not self.turn.pairs:
            return actions
        _, cos, sin = self.frame(self.extract_features(obs, self.features_extractor))
        return self.turn(actions, cos, sin)

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self._turned_back(super().forward(obs, deterministic), obs)

    def action_log_prob(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor]:
        actions, log_prob = super().action_log_prob(obs)
        return self._turned_back(actions, obs), log_prob


class EquivSACActor(_EquivSquashedGaussianActor, sac_policies.Actor):
    """SAC's squashed Gaussian actor, equivariant. :param group: The symmetry group"""


class _EquivCritic(CriticBase):
    """
    Critics whose every output (one Q-value, or ``n_quantiles``) is invariant: Q(F s, G a) = Q(s, a). With a
    rotation group, the input ``cat([features, actions])`` is put in the observation's frame once for all critics:
    the canonical observation, and the action turned into its frame (the same numbers as the frame of the whole input,
    and a backward pass to the action that skips the observation's frame).
    """

    def __init__(
        self, *args, net_arch: list[int], activation_fn: type[nn.Module] = nn.ReLU, group: Symmetry, **kwargs
    ) -> None:
        with skipped_draws() as skipped:  # SB3's critic networks, replaced below
            super().__init__(*args, net_arch=net_arch, activation_fn=activation_fn, **kwargs)
        self.group_spec = group
        inner = group.network_group
        n_outputs = getattr(self, "n_quantiles", 1)
        rep, copies = feature_inputs(inner, self.features_extractor.features_dim)
        rep_in = rep.copies(copies).direct_sum(inner.action)  # SB3 feeds cat([features, actions])
        self.frame = canonical_frame(group)
        self.action_turn = PairTurn(group.action_pairs, inner.action_dim, inverse=True)
        self.q_networks = []
        for i in range(self.n_critics):
            q_net = self._q_network(rep_in, net_arch, inner.trivial, activation_fn, n_outputs)
            self.add_module(f"qf{i}", q_net)
            self.q_networks.append(q_net)
        skipped.check_replaced(self)

    def _q_network(
        self,
        rep_in: Representation,
        net_arch: list[int],
        rep_out: Representation,
        activation_fn: type[nn.Module],
        n_outputs: int,
    ) -> nn.Module:
        """One invariant critic network, with ``n_outputs`` copies of the trivial representation ``rep_out``."""
        return EquivariantMLP(rep_in, net_arch, rep_out, activation_fn, out_channels=n_outputs)

    def _q_input(self, obs: PyTorchObs, actions: th.Tensor) -> th.Tensor:
        """What every critic network reads: SB3's ``cat([features, actions])``, in the observation's frame if any."""
        with th.set_grad_enabled(not self.share_features_extractor):
            features = self.extract_features(obs, self.features_extractor)
        if self.frame is None:
            return th.cat([features, actions], dim=1)
        canonical, cos, sin = self.frame(features)
        return th.cat([canonical, self.action_turn(actions, cos, sin)], dim=1)

    def _q_values(self, obs: PyTorchObs, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        """Every critic's output, from one ``_q_input``."""
        q_input = self._q_input(obs, actions)
        return tuple(q_net(q_input) for q_net in self.q_networks)


class EquivContinuousCritic(_EquivCritic, ContinuousCritic):
    """TD3/DDPG/SAC twin critics, invariant. :param group: The symmetry group"""

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        return self._q_values(obs, actions)

    def q1_forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        return self.q_networks[0](self._q_input(obs, actions))


class _EquivOffPolicy(GroupPolicy, OffPolicyBase):
    """
    Shared part of the off-policy ``EquivMlpPolicy`` classes: the group, the refused options, equivariant actor and
    critic classes, target networks that never serve a cached weight (``polyak_update`` writes through ``.data``) and,
    with a rotation group, one canonical frame for all networks, which recalls the frames of its latest inputs.
    """

    actor_class: type
    critic_class: type
    #: Whether the policy takes continuous rotation groups
    rotations = True
    #: The policy's name in SB3's ``policy_aliases``, for messages
    alias = "EquivMlpPolicy"

    def __init__(self, observation_space, action_space, lr_schedule: Schedule, *args, group=None, **kwargs) -> None:
        extractor = kwargs.get("features_extractor_class", self.default_extractor)
        reject_unsupported(kwargs.get("use_sde", False), extractor, self.observation_kind)
        record, spec = policy_group(
            group, observation_space, action_space, who=self.alias, rotations=self.rotations, kind=self.observation_kind
        )
        self._check_group(spec)
        kwargs["features_extractor_class"], kwargs["features_extractor_kwargs"] = group_features(
            spec, extractor, kwargs.get("features_extractor_kwargs")
        )
        self.group_record, self.group_spec = record, spec  # the actor and critics are built from them in super().__init__
        super().__init__(observation_space, action_space, lr_schedule, *args, **kwargs)
        self._keep_group(record, spec)

    def _check_group(self, spec: Symmetry) -> None:
        """Refuse a group the policy's networks cannot be exact to (all are taken here)."""

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        for target in ("actor_target", "critic_target"):
            if hasattr(self, target):
                set_weight_cache(getattr(self, target), False)
        share_frames(self)  # a training step reads its observations in the actor, the critic and their targets

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None):
        kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return self.actor_class(**kwargs, group=self.group_spec, **self._actor_options()).to(self.device)

    def _actor_options(self) -> dict[str, Any]:
        """Further keyword arguments of the actor class."""
        return {}

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None):
        kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return self.critic_class(**kwargs, group=self.group_spec).to(self.device)


class EquivTD3Policy(_EquivOffPolicy, td3_policies.TD3Policy):
    """
    TD3/DDPG policy with an equivariant actor and invariant critics. Takes ``MlpPolicy``'s arguments plus ``group``
    (registry name or ``GroupSpec``; default: the group registered for the algorithm's env id).
    """

    actor_class = EquivTD3Actor
    critic_class = EquivContinuousCritic


class EquivSACPolicy(_EquivOffPolicy, sac_policies.SACPolicy):
    """
    SAC policy with an equivariant squashed Gaussian actor and invariant critics. Takes ``MlpPolicy``'s arguments plus
    ``group``; ``use_sde=True`` is refused.
    """

    actor_class = EquivSACActor
    critic_class = EquivContinuousCritic


class EquivMultiInputTD3Policy(EquivTD3Policy):
    """``EquivTD3Policy`` for ``Dict`` observations (see ``EquivMultiInputActorCriticPolicy``)."""

    observation_kind = "dict"
    alias = "EquivMultiInputPolicy"


class EquivMultiInputSACPolicy(EquivSACPolicy):
    """``EquivSACPolicy`` for ``Dict`` observations (see ``EquivMultiInputActorCriticPolicy``)."""

    observation_kind = "dict"
    alias = "EquivMultiInputPolicy"

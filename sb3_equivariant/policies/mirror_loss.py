"""
``MirrorLossMlpPolicy``: SB3's plain ``MlpPolicy`` networks trained with the mirror (symmetry) loss of Yu, Turk & Liu
(SIGGRAPH 2018), the soft-constraint baseline that exact equivariance is compared with. It works with SB3's own
``PPO``, ``A2C`` and ``SAC``: the policy adds the gradient of ``w * mirror_loss`` to a tensor the algorithm's loss
always depends on (the log-probabilities), once per gradient step, before SB3 clips the gradients.
"""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.sac import policies as sac_policies

from sb3_equivariant.groups import GroupLike, GroupSpec, resolve_group
from sb3_equivariant.nn.mirror import check_weight, mirror_loss, with_loss_gradient
from sb3_equivariant.policies.bases import PolicyBase, ScheduledPolicyBase
from sb3_equivariant.policies.common import GroupPolicy, group_features, policy_group

#: Yu, Turk & Liu (2018) weigh their mean-squared mirror loss by 4
DEFAULT_MIRROR_LOSS_WEIGHT = 4.0


def action_outputs(policy: BasePolicy, obs: PyTorchObs) -> th.Tensor:
    """
    What the mirror loss compares: the action mean (``Box``) or the logits (``Discrete``) of an SB3 actor-critic
    policy (``action_net`` on the actor's latent, before any squashing or normalisation), or the pre-tanh mean of a
    squashed Gaussian actor (SAC's, TQC's) or of a policy holding one as ``actor``.

    :param policy: An ``ActorCriticPolicy`` (plain, equivariant or mirror-loss), a SAC/TQC policy or its actor
    :param obs: Observations, shape (batch, obs_dim)
    """
    if isinstance(policy, ActorCriticPolicy):
        features = BasePolicy.extract_features(policy, obs, policy.pi_features_extractor)
        return policy.action_net(policy.mlp_extractor.forward_actor(features))
    dist_params = getattr(getattr(policy, "actor", policy), "get_action_dist_params", None)
    if dist_params is None:
        raise ValueError(
            "the mirror loss needs an actor-critic policy or a squashed Gaussian actor (SAC, TQC), "
            f"not {type(policy).__name__}"
        )
    return dist_params(obs)[0]


def policy_mirror_loss(policy: BasePolicy, obs: PyTorchObs, group: GroupSpec) -> th.Tensor:
    """
    The (unweighted) mirror loss of a policy on a batch of states: the mean over the non-identity elements, the states
    and the output entries of ``(mu(F_g s) - G_g mu(s))^2``, ``mu`` as in ``action_outputs`` (for ``Discrete``,
    ``G_g`` permutes the logits). Zero for an exactly equivariant policy; differentiable.

    :param policy: See ``action_outputs``
    :param obs: Observations as the policy receives them, shape (batch, obs_dim), or arrays by key
    :param group: The symmetry group
    """
    flat = _flat(obs, group)
    if group.order == 1:
        return flat.new_zeros((), dtype=th.float32)
    obs_matrices = th.tensor(group.obs.matrices[1:], dtype=flat.dtype, device=flat.device)
    images = th.einsum("gij,bj->gbi", obs_matrices, flat).reshape(-1, group.obs_dim)
    outputs = action_outputs(policy, _as_obs(th.cat([flat, images]), group))
    obs = flat
    outputs, mirrored = outputs[: len(obs)], outputs[len(obs) :].reshape(group.order - 1, len(obs), -1)
    action_matrices = th.tensor(group.action.matrices[1:], dtype=outputs.dtype, device=outputs.device)
    return mirror_loss(outputs, mirrored, action_matrices)


def _flat(obs: PyTorchObs, group: GroupSpec) -> th.Tensor:
    """Observations as the flat vectors the group acts on (a ``Dict`` one's keys concatenated in the group's order)."""
    if isinstance(obs, dict):
        assert group.keys is not None  # the policy checked the group against its Dict space
        return th.cat([obs[key].reshape(len(obs[key]), -1) for key in group.keys.names], dim=1)
    return obs.reshape(-1, group.obs_dim)


def _as_obs(flat: th.Tensor, group: GroupSpec) -> PyTorchObs:
    """Flat vectors back as the policy takes them: arrays by key for a group of ``Dict`` observations."""
    return flat if group.keys is None else {key: flat[:, block] for key, block in group.keys.slices.items()}


def check_mirror_loss_weight(weight: float) -> float:
    """``weight`` as a float; ``ValueError`` unless it is a finite number >= 0."""
    return check_weight(weight, "mirror_loss_weight", meaning="0 turns the loss off")


class _MirrorLoss(PolicyBase):
    """
    Adds ``w * policy_mirror_loss`` on the observations of a training pass to the gradients: only with gradients
    enabled (not in rollouts or SAC's target computation), and keeps the unweighted value as ``last_mirror_loss``.
    """

    mirror_loss_weight: float
    group_spec: GroupSpec
    last_mirror_loss: float = float("nan")  # before the first gradient step

    def _add_mirror_loss(self, carrier: th.Tensor, obs: PyTorchObs) -> th.Tensor:
        if self.mirror_loss_weight == 0 or self.group_spec.order == 1 or not th.is_grad_enabled():
            return carrier
        loss = policy_mirror_loss(self, obs, self.group_spec)
        self.last_mirror_loss = loss.item()
        return with_loss_gradient(carrier, self.mirror_loss_weight * loss)


class _MirrorLossPolicy(GroupPolicy, ScheduledPolicyBase):
    """
    The arguments a mirror-loss policy adds to its SB3 class's: the weight, validated, and the group, resolved once
    and kept in its save file.
    """

    group_spec: GroupSpec
    #: The policy's name in SB3's ``policy_aliases``, for messages
    alias = "MirrorLossMlpPolicy"

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        *args: Any,
        mirror_loss_weight: float = DEFAULT_MIRROR_LOSS_WEIGHT,
        group: GroupLike | None = None,
        **kwargs: Any,
    ) -> None:
        self.mirror_loss_weight = check_mirror_loss_weight(mirror_loss_weight)
        record, spec = policy_group(
            group, observation_space, action_space, who=self.alias, rotations=False, exact=False, kind=self.observation_kind
        )
        assert isinstance(spec, GroupSpec)  # rotations=False refuses the others
        self.group_record, self.group_spec = record, spec  # the SAC actor is built from them in super().__init__
        if spec.keys is not None:  # the plain networks see the keys concatenated in the group's order
            kwargs["features_extractor_class"], kwargs["features_extractor_kwargs"] = group_features(
                spec, FlattenExtractor, None
            )
        super().__init__(observation_space, action_space, lr_schedule, *args, **kwargs)
        self._keep_group(record, spec)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "mirror_loss_weight": self.mirror_loss_weight}


class MirrorLossActorCriticPolicy(_MirrorLossPolicy, _MirrorLoss, ActorCriticPolicy):
    """
    PPO/A2C's ``MlpPolicy`` (same networks, same arguments) trained with the mirror loss of Yu, Turk & Liu
    ("Learning Symmetric and Low-Energy Locomotion", SIGGRAPH 2018): ``w * mean (mu(F_g s) - G_g mu(s))^2`` over the
    non-identity elements, the minibatch states and the entries of the action mean (``Box``) or the logits
    (``Discrete``), with their ``w = 4`` as the default. ``evaluate_actions``, which ``PPO.train`` and ``A2C.train``
    call once per gradient step, adds the loss's gradient to the returned log-probabilities, which every PPO and A2C
    loss is computed from; the algorithm's ``loss.backward()`` then includes exactly ``d(w * mirror_loss)/d theta``,
    whatever the other coefficients, before gradient clipping. The state-independent ``log_std`` is left alone.

    :param observation_space: Observation space (a flat ``Box``)
    :param action_space: Action space (``Box`` or ``Discrete``)
    :param lr_schedule: Learning rate schedule
    :param mirror_loss_weight: ``w``; 0 turns the loss off
    :param group: Registry name or ``GroupSpec``; default: the group registered for the algorithm's env id
    :param kwargs: Every other ``ActorCriticPolicy`` argument
    """

    def evaluate_actions(self, obs: PyTorchObs, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
        """
        ``ActorCriticPolicy.evaluate_actions``, with the log-probabilities carrying the mirror loss's gradient.

        :param obs: Observations
        :param actions: Actions
        :return: Values, log-probabilities (same values) and entropy
        """
        values, log_prob, entropy = super().evaluate_actions(obs, actions)
        return values, self._add_mirror_loss(log_prob, obs), entropy


class MirrorLossSACActor(_MirrorLoss, sac_policies.Actor):
    """
    SAC's squashed Gaussian actor, whose ``action_log_prob`` (called by ``SAC.train`` once per gradient step with
    gradients, on the replay observations) adds the mirror loss's gradient, on the pre-tanh mean, to the returned
    log-probabilities, from which the actor loss is always computed.

    :param mirror_loss_weight: ``w``; 0 turns the loss off
    :param group: The symmetry group (or its record)
    """

    def __init__(
        self, *args: Any, mirror_loss_weight: float = DEFAULT_MIRROR_LOSS_WEIGHT, group: GroupLike, **kwargs: Any
    ) -> None:
        super().__init__(*args, **kwargs)
        self.mirror_loss_weight = check_mirror_loss_weight(mirror_loss_weight)
        spec = resolve_group(group, who="MirrorLossMlpPolicy", rotations=False)
        assert isinstance(spec, GroupSpec)  # rotations=False: a rotation group is refused
        self.group_spec = spec

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(mirror_loss_weight=self.mirror_loss_weight, group=self.group_spec.to_record())
        return data

    def action_log_prob(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor]:
        actions, log_prob = super().action_log_prob(obs)
        return actions, self._add_mirror_loss(log_prob, obs)


class MirrorLossSACPolicy(_MirrorLossPolicy, sac_policies.SACPolicy):
    """
    SAC's ``MlpPolicy`` (same networks, same arguments) whose actor is trained with the mirror loss (see
    ``MirrorLossActorCriticPolicy``; default ``w = 4`` as in Yu, Turk & Liu 2018). The critics are unchanged.

    :param observation_space: Observation space (a flat ``Box``)
    :param action_space: Action space (``Box``)
    :param lr_schedule: Learning rate schedule
    :param mirror_loss_weight: ``w``; 0 turns the loss off
    :param group: Registry name or ``GroupSpec``; default: the group registered for the algorithm's env id
    :param kwargs: Every other ``SACPolicy`` argument
    """

    actor: MirrorLossSACActor

    @property
    def last_mirror_loss(self) -> float:
        """The actor's last (unweighted) mirror loss, NaN before the first gradient step."""
        return self.actor.last_mirror_loss

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> MirrorLossSACActor:
        kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return MirrorLossSACActor(**kwargs, mirror_loss_weight=self.mirror_loss_weight, group=self.group_spec).to(self.device)


class MirrorLossMultiInputActorCriticPolicy(MirrorLossActorCriticPolicy):
    """``MirrorLossActorCriticPolicy`` for ``Dict`` observations: the keys concatenated in the group's order."""

    observation_kind = "dict"
    alias = "MirrorLossMultiInputPolicy"


class MirrorLossMultiInputSACPolicy(MirrorLossSACPolicy):
    """``MirrorLossSACPolicy`` for ``Dict`` observations: the keys concatenated in the group's order."""

    observation_kind = "dict"
    alias = "MirrorLossMultiInputPolicy"


__all__ = [
    "DEFAULT_MIRROR_LOSS_WEIGHT",
    "MirrorLossActorCriticPolicy",
    "MirrorLossMultiInputActorCriticPolicy",
    "MirrorLossMultiInputSACPolicy",
    "MirrorLossSACActor",
    "MirrorLossSACPolicy",
    "action_outputs",
    "check_mirror_loss_weight",
    "policy_mirror_loss",
]

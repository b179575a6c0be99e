"""
Equivariant policies for Q-learning over discrete actions: SB3's DQN (``DQNPolicy``) here, sb3-contrib's QR-DQN in
``qrdqn.py``. The Q-network maps the observation to one Q-value per action (for QR-DQN, every quantile of each), and
the group permutes the actions: ``Q(F_g s) = P_g Q(s)``, exactly, for any weights. So the greedy action of a mirrored
state is the mirrored greedy action, and epsilon-greedy exploration (uniform over the actions otherwise) is
equivariant in distribution. The one exception is a tie: at a state the group fixes, two actions the group swaps have
equal Q-values, and the greedy choice (``argmax``) takes the first of them, as SB3 does; a mirrored agent would take
the other.
"""

from __future__ import annotations

from typing import Any

from gymnasium import spaces
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.dqn.policies import DQNPolicy, QNetwork

from sb3_equivariant.groups import GroupLike, Representation, Symmetry, resolve_group
from sb3_equivariant.nn import EquivariantMLP, skipped_draws
from sb3_equivariant.policies.bases import PolicyBase, ScheduledPolicyBase
from sb3_equivariant.policies.common import (
    GroupPolicy,
    feature_inputs,
    group_features,
    policy_group,
    reject_unsupported,
)


class GroupQNetwork(PolicyBase):
    """
    A Q-network built for a finite group (a ``GroupSpec``, an ``ImageGroupSpec`` or a record of one), which its own save
    file keeps as a record.
    """

    group_spec: Symmetry
    features_dim: int

    def _find_group(self, group: GroupLike) -> tuple[Representation, int]:
        """
        Find the group; return the representation of the network's input and its copies in the features (see
        ``feature_inputs``).
        """
        self.group_spec = resolve_group(group, who="EquivMlpPolicy", rotations=False)
        return feature_inputs(self.group_spec.network_group, self.features_dim)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "group": self.group_spec.to_record()}


class EquivQNetwork(GroupQNetwork, QNetwork):
    """
    DQN's Q-network as one equivariant MLP from the observation (``F``) to the Q-values (``P``, the permutation of the
    actions).

    :param group: The symmetry group (or its record)
    """

    def __init__(self, *args: Any, group: GroupLike, **kwargs: Any) -> None:
        with skipped_draws() as skipped:  # SB3's q_net, replaced below
            super().__init__(*args, **kwargs)
        rep, copies = self._find_group(group)
        # SB3 infers q_net as nn.Sequential from its own network; DQN only calls it
        self.q_net = EquivariantMLP(  # type: ignore[assignment]
            rep, self.net_arch, self.group_spec.network_group.action, self.activation_fn, in_channels=copies
        )
        skipped.check_replaced(self)


class EquivQLearningPolicy(GroupPolicy, ScheduledPolicyBase):
    """
    What the Q-learning ``EquivMlpPolicy`` classes share: the group (a finite group permuting ``Discrete`` actions)
    and the refused options. The target networks keep the weight cache: it sees ``polyak_update``'s ``.data`` writes,
    and spares an assembly per gradient step between target updates (DQN's default ``tau=1`` copies every few
    thousand steps).
    """

    #: The policy's name in SB3's ``policy_aliases``, for messages
    alias = "EquivMlpPolicy"

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        *args: Any,
        group: GroupLike | None = None,
        **kwargs: Any,
    ) -> None:
        extractor = kwargs.get("features_extractor_class", self.default_extractor)
        reject_unsupported(False, extractor, self.observation_kind)
        # rotations=False refuses rotation groups; the algorithms take Discrete actions only
        record, spec = policy_group(
            group, observation_space, action_space, who=self.alias, rotations=False, kind=self.observation_kind
        )
        kwargs["features_extractor_class"], kwargs["features_extractor_kwargs"] = group_features(
            spec, extractor, kwargs.get("features_extractor_kwargs")
        )
        self.group_record, self.group_spec = record, spec  # the Q-networks are built from them in super().__init__
        super().__init__(observation_space, action_space, lr_schedule, *args, **kwargs)
        self._keep_group(record, spec)


class EquivDQNPolicy(EquivQLearningPolicy, DQNPolicy):
    """
    DQN policy whose Q-network and target are equivariant: ``Q(F_g s) = P_g Q(s)``. Takes ``MlpPolicy``'s arguments
    plus ``group`` (registry name or ``GroupSpec``; default: the group registered for the algorithm's env id).
    """

    def make_q_net(self) -> QNetwork:
        net_args = self._update_features_extractor(self.net_args, features_extractor=None)
        return EquivQNetwork(**net_args, group=self.group_spec).to(self.device)


class EquivMultiInputDQNPolicy(EquivDQNPolicy):
    """``EquivDQNPolicy`` for ``Dict`` observations (see ``EquivMultiInputActorCriticPolicy``)."""

    observation_kind = "dict"
    alias = "EquivMultiInputPolicy"

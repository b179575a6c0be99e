"""
``"EquivMlpPolicy"`` for sb3-contrib's QR-DQN: every quantile of the Q-values permuted with the actions,
``Z_k(F_g s) = P_g Z_k(s)`` for each quantile ``k`` (see ``q_learning``). Importing it needs sb3-contrib.
"""

from __future__ import annotations

from typing import Any

from sb3_contrib.qrdqn.policies import QRDQNPolicy, QuantileNetwork

from sb3_equivariant.algorithms import register_policies
from sb3_equivariant.groups import GroupLike
from sb3_equivariant.nn import EquivariantMLP, skipped_draws
from sb3_equivariant.policies.cnn_features import EquivCnnExtractor
from sb3_equivariant.policies.q_learning import EquivQLearningPolicy, GroupQNetwork


class EquivQuantileNetwork(GroupQNetwork, QuantileNetwork):
    """
    QR-DQN's quantile network as one equivariant MLP from the observation to ``n_quantiles`` copies of the actions'
    permutation representation, in QR-DQN's layout (quantile-major: ``view(-1, n_quantiles, n_actions)``).

    :param group: The symmetry group (or its record)
    """

    def __init__(self, *args: Any, group: GroupLike, **kwargs: Any) -> None:
        with skipped_draws() as skipped:  # sb3-contrib's quantile_net, replaced below
            super().__init__(*args, **kwargs)
        rep, copies = self._find_group(group)
        action = self.group_spec.network_group.action
        # sb3-contrib infers quantile_net as nn.Sequential from its own network; QR-DQN only calls it
        self.quantile_net = EquivariantMLP(  # type: ignore[assignment]
            rep, self.net_arch, action, self.activation_fn, in_channels=copies, out_channels=self.n_quantiles
        )
        skipped.check_replaced(self)


class EquivQRDQNPolicy(EquivQLearningPolicy, QRDQNPolicy):
    """
    QR-DQN policy whose quantile network and target are equivariant. Takes ``MlpPolicy``'s arguments plus ``group``.
    """

    def make_quantile_net(self) -> QuantileNetwork:
        net_args = self._update_features_extractor(self.net_args, features_extractor=None)
        return EquivQuantileNetwork(**net_args, group=self.group_spec).to(self.device)


class EquivCnnQRDQNPolicy(EquivQRDQNPolicy):
    """QR-DQN policy on images, every quantile permuted with the actions (see ``EquivCnnDQNPolicy``)."""

    observation_kind = "image"
    alias = "EquivCnnPolicy"
    default_extractor = EquivCnnExtractor


register_policies("sb3_contrib")  # when this module's import is what imported sb3-contrib, the names are added here

"""
``"EquivMlpPolicy"`` and ``"EquivLinearPolicy"`` for sb3-contrib's ARS (Augmented Random Search): the policy network is
one equivariant map from the observation to the action (``Box``: the action, through ``tanh`` when squashed, which
commutes with signed permutations) or to the logits (``Discrete``: permuted with the actions, and the action is their
argmax, equivariant but at ties as in ``q_learning``). ARS perturbs and updates ``parameters_to_vector`` of the policy:
those are the equivariant maps' free coefficients, so every candidate it tries is exactly equivariant. Importing it
needs sb3-contrib.
"""

from __future__ import annotations

from typing import Any

from gymnasium import spaces
from sb3_contrib import ARS
from sb3_contrib.ars.policies import ARSPolicy
from torch import nn

from sb3_equivariant.algorithms import register_policies
from sb3_equivariant.construction import observe_setup
from sb3_equivariant.groups import GroupLike
from sb3_equivariant.nn import EquivariantMLP
from sb3_equivariant.policies.common import GroupPolicy, policy_group

observe_setup(ARS)  # ARS builds its policy in its own _setup_model, not in an on- or off-policy algorithm's


class EquivARSPolicy(GroupPolicy, ARSPolicy):
    """
    ARS's ``MlpPolicy`` as one equivariant MLP (``net_arch`` counts hidden units, multiples of the group order). Takes
    ``MlpPolicy``'s arguments plus ``group`` (registry name or ``GroupSpec``; default: the group registered for the
    algorithm's env id). Unlike sb3-contrib's, its files keep ``with_bias`` and ``squash_output``.

    :param group: The symmetry group
    """

    #: The policy's name in ARS's ``policy_aliases``, for messages
    alias = "EquivMlpPolicy"

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        with_bias: bool = True,
        squash_output: bool = True,
        group: GroupLike | None = None,
    ) -> None:
        record, spec = policy_group(group, observation_space, action_space, who=self.alias, rotations=False)
        super().__init__(observation_space, action_space, net_arch, activation_fn, with_bias, squash_output)
        self.with_bias = with_bias
        inner = spec.network_group  # the group itself: rotations are refused
        network = EquivariantMLP(inner.obs, self.net_arch, inner.action, activation_fn, bias=with_bias)
        # ARS builds action_net as nn.Sequential of its MLP (and a Tanh when squashed); a network of the same form
        squashed = isinstance(action_space, spaces.Box) and squash_output
        self.action_net = nn.Sequential(network, nn.Tanh()) if squashed else nn.Sequential(network)
        self._keep_group(record, spec)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "with_bias": self.with_bias, "squash_output": self.squash_output}


class EquivARSLinearPolicy(EquivARSPolicy):
    """
    ARS's ``LinearPolicy``, equivariant: one equivariant linear map, without bias and unsquashed by default (ARS clips
    the action to its bounds).

    :param group: The symmetry group
    """

    alias = "EquivLinearPolicy"

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        with_bias: bool = False,
        squash_output: bool = False,
        group: GroupLike | None = None,
    ) -> None:
        super().__init__(
            observation_space, action_space, net_arch=[], with_bias=with_bias, squash_output=squash_output, group=group
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        parameters = super()._get_constructor_parameters()
        del parameters["net_arch"], parameters["activation_fn"]
        return parameters


register_policies("sb3_contrib")  # when this module's import is what imported sb3-contrib, the names are added here

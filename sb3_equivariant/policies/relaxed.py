"""
``RelaxedEquivMlpPolicy``: the equivariant policies with a residual pathway prior on the actor (PPO, A2C, SAC, TD3,
DDPG). The actor is the exact network plus an unconstrained MLP whose output starts at zero and is held small by an
L2 prior (``ResidualPathway``): exactly equivariant at initialisation, it leaves exactness only where the returns pay
for it, e.g. to pick a leg at a mirror-symmetric state. Critics and values stay exactly invariant.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.preprocessing import get_action_dim
from torch import nn

from sb3_equivariant.nn import EquivariantMLP, ResidualPathway
from sb3_equivariant.nn.relaxed import check_relaxed_weight
from sb3_equivariant.policies.actor_critic import EquivActorCriticPolicy, EquivMlpExtractor
from sb3_equivariant.policies.bases import ActorBase, PolicyBase
from sb3_equivariant.policies.off_policy import EquivSACActor, EquivSACPolicy, EquivTD3Actor, EquivTD3Policy

#: Default weight of the prior on the free pathway's output (see ``benchmarks/results/relaxed_weight.md``)
DEFAULT_RELAXED_WEIGHT = 0.1


class _Relaxed(PolicyBase):
    """The two options every relaxed policy and actor takes, validated, and kept in its save file."""

    relaxed_weight: float
    relaxed_net_arch: list[int] | None
    #: A rotation group's policy has no symmetric-state trap to leave: its frame breaks every tie
    rotations = False
    alias = "RelaxedEquivMlpPolicy"

    def __init__(
        self,
        *args: Any,
        relaxed_weight: float = DEFAULT_RELAXED_WEIGHT,
        relaxed_net_arch: list[int] | None = None,
        **kwargs: Any,
    ) -> None:
        self.relaxed_weight = check_relaxed_weight(relaxed_weight)
        self.relaxed_net_arch = None if relaxed_net_arch is None else list(relaxed_net_arch)
        super().__init__(*args, **kwargs)
        self._relax_network()

    def _relax_network(self) -> None:
        """An actor gives its equivariant network the free pathway here, once built; a policy builds it with it."""

    def _relaxed_options(self) -> dict[str, Any]:
        return {"relaxed_weight": self.relaxed_weight, "relaxed_net_arch": self.relaxed_net_arch}

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), **self._relaxed_options()}


class RelaxedEquivActorCriticPolicy(_Relaxed, EquivActorCriticPolicy):
    """
    PPO/A2C's ``EquivMlpPolicy`` whose action mean (or logits) is ``exact(s) + free(s)``: ``exact`` is the equivariant
    actor (hidden layers and head in one network), ``free`` a plain MLP with its output layer at zero, trained under
    the prior ``relaxed_weight * mean |free(s)|^2``. The value network is unchanged (exactly invariant).

    :param relaxed_weight: Weight of the prior (0: none)
    :param relaxed_net_arch: Hidden units of the free pathway (default: the actor's)
    :param kwargs: Every ``EquivMlpPolicy`` argument
    """

    def _actor_units(self) -> tuple[list[int], list[int]]:
        arch = self.net_arch
        if isinstance(arch, dict):
            return list(arch.get("pi", [])), list(arch.get("vf", []))
        return list(arch), list(arch)

    def _build_mlp_extractor(self) -> None:
        # the actor's hidden layers live in the action net, beside the free pathway, which also reads the observation
        _, vf_units = self._actor_units()
        hidden_gain = np.sqrt(2) if self.ortho_init else None
        self.mlp_extractor = EquivMlpExtractor(self.network_group, dict(pi=[], vf=vf_units), self.activation_fn, hidden_gain)

    def _make_action_net(self) -> nn.Module:
        spec = self.network_group  # the policy's own group: relaxed policies take finite groups only
        pi_units, _ = self._actor_units()
        hidden_gain = np.sqrt(2) if self.ortho_init else None
        exact = EquivariantMLP(
            spec.obs,
            pi_units,
            spec.action,
            self.activation_fn,
            hidden_gain=hidden_gain,
            output_gain=0.01 if self.ortho_init else None,
        )
        free_units = pi_units if self.relaxed_net_arch is None else self.relaxed_net_arch
        return ResidualPathway(
            exact,
            in_features=spec.obs_dim,
            out_features=spec.action_dim,
            hidden_units=free_units,
            activation_fn=self.activation_fn,
            weight=self.relaxed_weight,
            hidden_gain=hidden_gain,
        )


class _RelaxedActor(_Relaxed, ActorBase):
    """An off-policy actor whose equivariant network ``attribute`` (in ``net_arch`` units) gets a free pathway."""

    def _relax(self, exact: nn.Module) -> ResidualPathway:
        units = self.net_arch if self.relaxed_net_arch is None else self.relaxed_net_arch
        return ResidualPathway(
            exact,
            in_features=self.features_dim,
            out_features=get_action_dim(self.action_space),
            hidden_units=units,
            activation_fn=self.activation_fn,
            weight=self.relaxed_weight,
        )


class RelaxedEquivTD3Actor(_RelaxedActor, EquivTD3Actor):
    """TD3's actor ``tanh(exact(s) + free(s))``. :param relaxed_weight: see ``ResidualPathway``"""

    def _relax_network(self) -> None:
        self.mu[0] = self._relax(self.mu[0])


class RelaxedEquivSACActor(_RelaxedActor, EquivSACActor):
    """SAC's actor with mean ``exact(s) + free(s)`` (the log-std stays exact). :param relaxed_weight: see above"""

    def _relax_network(self) -> None:
        self.net = self._relax(self.net)


class _RelaxedOffPolicy(_Relaxed):
    """An off-policy policy that passes its relaxed options on to its actor."""

    def _actor_options(self) -> dict[str, Any]:
        return self._relaxed_options()


class RelaxedEquivTD3Policy(_RelaxedOffPolicy, EquivTD3Policy):
    """TD3/DDPG's ``EquivMlpPolicy`` with a relaxed actor (``RelaxedEquivTD3Actor``); critics exactly invariant."""

    actor_class = RelaxedEquivTD3Actor


class RelaxedEquivSACPolicy(_RelaxedOffPolicy, EquivSACPolicy):
    """SAC's ``EquivMlpPolicy`` with a relaxed actor (``RelaxedEquivSACActor``); critics exactly invariant."""

    actor_class = RelaxedEquivSACActor

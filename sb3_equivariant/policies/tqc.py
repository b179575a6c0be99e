"""
The equivariant policy of sb3-contrib's TQC, from the parts of ``off_policy.py``: an equivariant squashed Gaussian
actor and critics whose every quantile is invariant: ``"EquivMlpPolicy"`` of TQC (its entry in
``sb3_equivariant.algorithms``).
"""

from __future__ import annotations

import torch as th
from sb3_contrib.tqc import policies as tqc_policies
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn

from sb3_equivariant.algorithms import register_policies
from sb3_equivariant.policies.off_policy import _EquivCritic, _EquivOffPolicy, _EquivSquashedGaussianActor


class EquivTQCActor(_EquivSquashedGaussianActor, tqc_policies.Actor):
    """TQC's squashed Gaussian actor, equivariant. :param group: The symmetry group"""


class EquivTQCCritic(_EquivCritic, tqc_policies.Critic):
    """TQC's quantile critics, every quantile invariant. :param group: The symmetry group"""

    # sb3-contrib infers Critic.q_networks as a list of nn.Sequential from its own networks; TQC only calls them
    q_networks: list[nn.Module]  # type: ignore[assignment]

    def forward(self, obs: PyTorchObs, action: th.Tensor) -> th.Tensor:
        q_input = self._q_input(obs, action)
        return th.stack(tuple(q_net(q_input) for q_net in self.q_networks), dim=1)


class EquivTQCPolicy(_EquivOffPolicy, tqc_policies.TQCPolicy):
    """
    TQC policy with an equivariant squashed Gaussian actor and critics whose every quantile is invariant. Takes
    ``MlpPolicy``'s arguments (``n_quantiles`` included) plus ``group``; ``use_sde=True`` is refused.
    """

    actor_class = EquivTQCActor
    critic_class = EquivTQCCritic


class EquivMultiInputTQCPolicy(EquivTQCPolicy):
    """``EquivTQCPolicy`` for ``Dict`` observations (see ``EquivMultiInputActorCriticPolicy``)."""

    observation_kind = "dict"
    alias = "EquivMultiInputPolicy"


register_policies("sb3_contrib")  # when this module's import is what imported sb3-contrib, TQC's names are added here

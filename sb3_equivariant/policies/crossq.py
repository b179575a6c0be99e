"""
The equivariant policy of sb3-contrib's CrossQ: ``"EquivMlpPolicy"`` of CrossQ (its entry in
``sb3_equivariant.algorithms``), from the parts of ``off_policy.py``. CrossQ has no target networks; instead its
networks renormalise the input of every layer with batch statistics (in the critics, those of the observations and the
next observations together). Here each of those layers is an ``EquivariantBatchRenorm``, whose statistics and affine
map stay symmetric under the group, so the actor is equivariant and every critic invariant in training mode (batch
statistics) as in evaluation mode (running statistics).
"""

from __future__ import annotations

from typing import Any

import torch as th
from sb3_contrib.crossq import policies as crossq_policies
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn

from sb3_equivariant.algorithms import register_policies
from sb3_equivariant.errors import UserError
from sb3_equivariant.groups import Representation, RotationSpec, Symmetry
from sb3_equivariant.nn import EquivariantBatchRenorm, RenormMLP, RenormSettings
from sb3_equivariant.policies.bases import PolicyBase
from sb3_equivariant.policies.off_policy import _EquivCritic, _EquivOffPolicy, _EquivSquashedGaussianActor


class _Renormalised(PolicyBase):
    """
    What the CrossQ actor and critics share: their renormalisation settings (``None``: CrossQ's ``batch_norm=False``),
    kept in their files, and the training mode of their ``EquivariantBatchRenorm`` layers, which CrossQ sets apart from
    the rest of the module.
    """

    renorm: RenormSettings | None

    def __init__(
        self,
        *args,
        batch_norm: bool = True,
        batch_norm_momentum: float = 0.01,
        batch_norm_eps: float = 0.001,
        renorm_warmup_steps: int = 100_000,
        **kwargs,
    ) -> None:
        # kept before nn.Module.__init__, in which the networks are built
        self.renorm = RenormSettings(batch_norm_momentum, batch_norm_eps, renorm_warmup_steps) if batch_norm else None
        super().__init__(
            *args,
            batch_norm=batch_norm,
            batch_norm_momentum=batch_norm_momentum,
            batch_norm_eps=batch_norm_eps,
            renorm_warmup_steps=renorm_warmup_steps,
            **kwargs,
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        settings = self.renorm if self.renorm is not None else RenormSettings()
        return {
            **super()._get_constructor_parameters(),
            "batch_norm": self.renorm is not None,
            "batch_norm_momentum": settings.momentum,
            "batch_norm_eps": settings.eps,
            "renorm_warmup_steps": settings.warmup_steps,
        }

    def set_bn_training_mode(self, mode: bool) -> None:
        """
        Put the renormalisation layers in training mode (batch statistics, running ones updated) or evaluation mode.

        :param mode: Whether to train
        """
        for module in self.modules():
            if isinstance(module, EquivariantBatchRenorm):
                module.train(mode)


class EquivCrossQActor(_Renormalised, _EquivSquashedGaussianActor, crossq_policies.Actor):
    """
    CrossQ's squashed Gaussian actor, equivariant, with an ``EquivariantBatchRenorm`` before each layer (none without
    hidden layers, as CrossQ's). Takes CrossQ's actor arguments plus ``group``.

    :param group: The symmetry group
    """

    def _network(
        self, rep_in: Representation, net_arch: list[int], rep_out: Representation, activation_fn: type[nn.Module]
    ) -> nn.Module:
        if self.renorm is None or not net_arch:
            return super()._network(rep_in, net_arch, rep_out, activation_fn)
        return RenormMLP(rep_in, net_arch, rep_out, activation_fn, settings=self.renorm)


class EquivCrossQCritic(_Renormalised, _EquivCritic, crossq_policies.CrossQCritic):
    """
    CrossQ's critics, invariant, with an ``EquivariantBatchRenorm`` before each layer; the input's renormalises the
    observation and the action together (``F (+) G``). Takes CrossQ's critic arguments plus ``group``.

    :param group: The symmetry group
    """

    def _q_network(
        self,
        rep_in: Representation,
        net_arch: list[int],
        rep_out: Representation,
        activation_fn: type[nn.Module],
        n_outputs: int,
    ) -> nn.Module:
        if self.renorm is None:
            return super()._q_network(rep_in, net_arch, rep_out, activation_fn, n_outputs)
        return RenormMLP(rep_in, net_arch, rep_out, activation_fn, out_channels=n_outputs, settings=self.renorm)

    def forward(self, obs: PyTorchObs, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        return self._q_values(obs, actions)


class EquivCrossQPolicy(_EquivOffPolicy, crossq_policies.CrossQPolicy):
    """
    CrossQ policy with an equivariant squashed Gaussian actor and invariant critics, their batch renormalisation kept
    symmetric. Takes ``MlpPolicy``'s arguments (``batch_norm``, ``batch_norm_momentum``, ``batch_norm_eps``,
    ``renorm_warmup_steps`` included) plus ``group`` (a finite group); ``use_sde=True`` is refused.
    """

    actor_class = EquivCrossQActor
    critic_class = EquivCrossQCritic

    def _check_group(self, spec: Symmetry) -> None:
        if isinstance(spec, RotationSpec):
            raise UserError(
                f"CrossQ's EquivMlpPolicy takes finite groups, and '{spec.name}' is the continuous rotation group "
                f"{spec.group_name}, whose canonical frame its batch renormalisation is not built for: pass a finite "
                "subgroup, e.g. policy_kwargs=dict(group='Reacher-v5/C4')"
            )


register_policies("sb3_contrib")  # when this module's import is what imported sb3-contrib, CrossQ's names are added here

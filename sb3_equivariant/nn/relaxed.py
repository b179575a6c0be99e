"""
Relaxed equivariance (a residual pathway prior): an exactly equivariant network with an unconstrained pathway beside
it, zero at initialisation and held small by an L2 prior on its output (no SB3 here).
"""

from __future__ import annotations

import numpy as np
import torch as th
from torch import nn

from sb3_equivariant.groups import Representation
from sb3_equivariant.nn.mirror import check_weight, with_loss_gradient
from sb3_equivariant.nn.mlp import EquivariantMLP


def plain_representation(dim: int) -> Representation:
    """The representation of the one-element group on ``dim`` coordinates: equivariant layers on it are plain ones."""
    return Representation(np.eye(dim)[None], np.zeros((1, 1), dtype=np.int64), "plain")


#: The largest weight of the prior: far past it, ``weight * |free(x)|^2`` and its gradient overflow float32 (NaN
#: parameters), while a weight this large already holds the free pathway at zero
MAX_RELAXED_WEIGHT = 1e6


def check_relaxed_weight(weight: float) -> float:
    """``weight`` as a float; ``ValueError`` unless it is a finite number from 0 to ``MAX_RELAXED_WEIGHT``."""
    meaning = "0: no prior on the free pathway; larger weights overflow float32 training"
    return check_weight(weight, "relaxed_weight", maximum=MAX_RELAXED_WEIGHT, meaning=meaning)


class ResidualPathway(nn.Module):
    """
    ``exact(x)`` with the output of an unconstrained MLP ``free(x)`` added to its first ``out_features`` entries
    (Finzi, Benton & Wilson, "Residual Pathway Priors for Soft Equivariance Constraints", 2021). The free pathway's
    output layer starts at zero, so the sum is exactly as equivariant as ``exact`` at initialisation, and leaves it
    only where training pays for it against the prior ``weight * mean over the batch of |free(x)|^2``. The prior's
    gradient is carried by the output of every call made with gradients (``with_loss_gradient``), so it joins any
    training loop that backpropagates through this module once per such call; its last value is ``last_prior``.

    :param exact: The equivariant network, from ``in_features`` inputs to at least ``out_features`` outputs
    :param in_features: Inputs of both pathways
    :param out_features: Leading outputs of ``exact`` the free pathway adds to
    :param hidden_units: Hidden layers of the free pathway
    :param activation_fn: Its point-wise activation class
    :param weight: Weight of the L2 prior (0: none)
    :param hidden_gain: Initialisation gain of its hidden layers, as for ``EquivariantMLP``
    """

    def __init__(
        self,
        exact: nn.Module,
        *,
        in_features: int,
        out_features: int,
        hidden_units: list[int],
        activation_fn: type[nn.Module],
        weight: float,
        hidden_gain: float | None = None,
    ) -> None:
        super().__init__()
        self.exact = exact
        self.free = EquivariantMLP(
            plain_representation(in_features),
            list(hidden_units),
            plain_representation(1),
            activation_fn,
            out_channels=out_features,
            hidden_gain=hidden_gain,
            output_gain=0.0,
        )
        self.out_features = out_features
        self.weight = check_relaxed_weight(weight)
        self._last_prior: th.Tensor | None = None

    def forward(self, x: th.Tensor) -> th.Tensor:
        out, free = self.exact(x), self.free(x)
        k = self.out_features
        out = out + free if out.shape[-1] == k else th.cat([out[..., :k] + free, out[..., k:]], dim=-1)
        if th.is_grad_enabled() and free.requires_grad:
            prior = free.pow(2).sum(-1).mean()
            self._last_prior = prior.detach()  # kept as a tensor: no device sync in the training pass
            if self.weight > 0:
                out = with_loss_gradient(out, self.weight * prior)
        return out

    @property
    def last_prior(self) -> float:
        """``mean |free(x)|^2`` of the last call with gradients (NaN before the first)."""
        return float("nan") if self._last_prior is None else float(self._last_prior)

    def extra_repr(self) -> str:
        return f"relaxed_weight={self.weight}"

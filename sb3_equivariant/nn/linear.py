"""``EquivariantLinear``: one linear layer constrained to commute with a group, by construction."""

from __future__ import annotations

import torch as th

from sb3_equivariant.groups import Representation
from sb3_equivariant.nn.affine import AffineSpec, EquivariantMaps


class EquivariantLinear(EquivariantMaps):
    """
    Linear map from ``in_channels`` copies of ``rep_in`` to ``out_channels`` copies of ``rep_out`` that satisfies
    ``W (I (x) F_g) = (I (x) G_g) W`` for every weight setting: one of ``EquivariantMaps``, as an ``EquivariantMLP``
    without hidden layers would be.

    :param rep_in: Representation of one input channel
    :param rep_out: Representation of one output channel, of the same group
    :param in_channels: Number of input copies of ``rep_in``
    :param out_channels: Number of output copies of ``rep_out``
    :param bias: Whether to add an (invariant) bias
    :param gain: Initialisation gain (``None``: PyTorch's default init; a number: SB3's orthogonal init gain)
    :param cache_weight: Whether gradient-free calls may reuse the assembled weight
    """

    def __init__(
        self,
        rep_in: Representation,
        rep_out: Representation,
        in_channels: int = 1,
        out_channels: int = 1,
        *,
        bias: bool = True,
        gain: float | None = None,
        cache_weight: bool = True,
    ) -> None:
        super().__init__([AffineSpec(rep_in, rep_out, in_channels, out_channels, gain, bias)], cache_weight)
        self.rep_in, self.in_channels = rep_in, in_channels
        self.out_rep, self.out_channels = rep_out, out_channels
        self.in_features, self.out_features = rep_in.dim * in_channels, rep_out.dim * out_channels

    def forward(self, x: th.Tensor) -> th.Tensor:
        return self.apply_maps(x)

    def weight_and_bias(self) -> tuple[th.Tensor, th.Tensor | None]:
        """The assembled weight (out_features, in_features) and bias (out_features,) or ``None``."""
        return self.weights()[0]

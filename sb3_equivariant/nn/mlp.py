"""``EquivariantMLP``: equivariant affine layers and point-wise activations, all weights assembled in one gather."""

from __future__ import annotations

import numbers

import torch as th
from torch import nn

from sb3_equivariant.groups import Representation
from sb3_equivariant.nn.affine import AffineSpec, EquivariantMaps


def hidden_channels(units: int, order: int) -> int:
    """
    Channels of the regular representation that give ``units`` hidden units.

    :param units: Hidden units, as in a plain MLP's ``net_arch``
    :param order: Order of the group
    """
    if isinstance(units, bool) or not isinstance(units, numbers.Integral):
        raise ValueError(f"hidden layer sizes must be integers, got {units!r} (write net_arch=[64, 64], not [64.0, 64.0])")
    if units <= 0 or units % order:
        raise ValueError(
            f"hidden layer size {units} is not a positive multiple of the group order {order}: hidden features are "
            f"channels of the regular representation ({order} units each); use e.g. {max(order, units // order * order)}"
        )
    return units // order


class EquivariantMLP(EquivariantMaps):
    """
    MLP equivariant from ``rep_in`` to ``rep_out``; with the trivial group it is an ordinary MLP.

    Hidden layer i has ``hidden_units[i]`` units, i.e. ``hidden_units[i] / |G|`` channels of the regular
    representation, followed by the point-wise activation (which commutes with permutations). Without ``rep_out``
    the output is the last hidden layer (after its activation), as in SB3's ``MlpExtractor``. The layers are
    ``EquivariantMaps``: one flat parameter ``coefficients``, one gather per training pass, cached weights without
    gradients.

    :param rep_in: Representation of one input channel
    :param hidden_units: Units per hidden layer (multiples of the group order)
    :param rep_out: Representation of one output channel, or ``None`` for no output layer
    :param activation_fn: Point-wise activation class
    :param in_channels: Input copies of ``rep_in``
    :param out_channels: Output copies of ``rep_out``
    :param hidden_gain: Initialisation gain of the hidden layers, see ``EquivariantMaps.reset_parameters``
    :param output_gain: Initialisation gain of the output layer
    :param bias: Whether the layers have (invariant) biases
    :param cache_weight: Whether gradient-free calls may reuse the assembled weights
    """

    def __init__(
        self,
        rep_in: Representation,
        hidden_units: list[int],
        rep_out: Representation | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        *,
        in_channels: int = 1,
        out_channels: int = 1,
        hidden_gain: float | None = None,
        output_gain: float | None = None,
        bias: bool = True,
        cache_weight: bool = True,
    ) -> None:
        regular = rep_in.regular()
        specs = []
        rep, channels = rep_in, in_channels
        for units in hidden_units:
            width = hidden_channels(units, rep_in.order)
            specs.append(AffineSpec(rep, regular, channels, width, hidden_gain, bias))
            rep, channels = regular, width
        if rep_out is not None:
            specs.append(AffineSpec(rep, rep_out, channels, out_channels, output_gain, bias))
            rep, channels = rep_out, out_channels
        super().__init__(specs, cache_weight)
        self.rep_in, self.in_channels = rep_in, in_channels
        self.out_rep, self.out_channels = rep, channels
        self.in_features, self.out_features = rep_in.dim * in_channels, rep.dim * channels
        self.n_activations = len(hidden_units)
        self.activation = activation_fn()

    def forward(self, x: th.Tensor) -> th.Tensor:
        return self.apply_maps(x, self.activation, self.n_activations)

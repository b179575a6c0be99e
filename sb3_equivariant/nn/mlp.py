"""``EquivariantMLP``: an MLP whose hidden features are channels of the group's regular representation."""

from __future__ import annotations

from torch import nn

from sb3_equivariant.groups import Representation
from sb3_equivariant.nn.linear import EquivariantLinear


def hidden_channels(units: int, order: int) -> int:
    """
    Channels of the regular representation that give ``units`` hidden units.

    :param units: Hidden units, as in a plain MLP's ``net_arch``
    :param order: Order of the group
    """
    if units <= 0 or units % order:
        raise ValueError(
            f"hidden layer size {units} is not a positive multiple of the group order {order}: hidden features are "
            f"channels of the regular representation ({order} units each); use e.g. {max(order, units // order * order)}"
        )
    return units // order


class EquivariantMLP(nn.Module):
    """
    MLP equivariant from ``rep_in`` to ``rep_out``; with the trivial group it is an ordinary MLP.

    Hidden layer i has ``hidden_units[i]`` units, i.e. ``hidden_units[i] / |G|`` channels of the regular
    representation, followed by the point-wise activation (which commutes with permutations).
    Without ``rep_out`` the output is the last hidden layer (after its activation), as SB3's ``MlpExtractor`` does.

    :param rep_in: Representation of the input
    :param hidden_units: Units per hidden layer (multiples of the group order)
    :param rep_out: Representation of the output, or ``None`` for no output layer
    :param activation_fn: Point-wise activation class
    :param in_channels: Input copies of ``rep_in``
    :param out_channels: Output copies of ``rep_out``
    :param hidden_gain: Initialisation gain of the hidden layers (``None``: PyTorch's default init)
    :param output_gain: Initialisation gain of the output layer (``None``: PyTorch's default init)
    """

    def __init__(
        self,
        rep_in: Representation,
        hidden_units: list[int],
        rep_out: Representation | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        in_channels: int = 1,
        out_channels: int = 1,
        hidden_gain: float | None = None,
        output_gain: float | None = None,
    ) -> None:
        super().__init__()
        regular = rep_in.regular()
        layers: list[nn.Module] = []
        rep, channels = rep_in, in_channels
        for units in hidden_units:
            width = hidden_channels(units, rep_in.order)
            layers += [EquivariantLinear(rep, regular, channels, width, gain=hidden_gain), activation_fn()]
            rep, channels = regular, width
        if rep_out is not None:
            layers.append(EquivariantLinear(rep, rep_out, channels, out_channels, gain=output_gain))
            rep, channels = rep_out, out_channels
        self.net = nn.Sequential(*layers)
        self.out_rep, self.out_channels = rep, channels
        self.out_features = rep.dim * channels

    def forward(self, x):
        return self.net(x)

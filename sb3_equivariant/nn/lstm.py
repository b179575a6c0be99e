"""``EquivariantLSTM``: an LSTM whose gates are equivariant maps, with hidden and cell states in the regular representation."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import cast

import torch as th

from sb3_equivariant.groups import Representation
from sb3_equivariant.nn.affine import AffineSpec, EquivariantMaps
from sb3_equivariant.nn.mlp import hidden_channels

#: The LSTM's gates, in PyTorch's order (the rows of ``weight_ih`` and ``weight_hh``)
GATES = 4


class EquivariantLSTM(EquivariantMaps):
    """
    A multi-layer LSTM, called as ``torch.nn.LSTM`` is (sequence first: input ``(seq, batch, input_size)`` and state
    ``(h, c)``, each ``(num_layers, batch, hidden_size)``), that is equivariant: the hidden and cell states are
    ``hidden_size / |G|`` channels of the regular representation, and each gate's pre-activation is an equivariant
    map of the layer's input and of the hidden state. The gates' sigmoid and tanh and the products and sums of the
    cell update act entry by entry, so they commute with the regular representation's permutations: from states
    ``(P h, P c)`` the mirrored input sequence gives the mirrored outputs and states at every step. With the trivial
    group it is ``torch.nn.LSTM`` (the same fused kernel, weights and biases in its layout).

    Weights and biases start as ``torch.nn.LSTM``'s do, with the variance of its uniform
    ``(-1/sqrt(hidden_size), 1/sqrt(hidden_size))`` init.

    :param rep_in: Representation of the input
    :param hidden_size: Hidden units per layer (a multiple of the group order)
    :param num_layers: Stacked layers
    :param cache_weight: Whether gradient-free calls may reuse the assembled weights
    """

    def __init__(self, rep_in: Representation, hidden_size: int, num_layers: int = 1, *, cache_weight: bool = True) -> None:
        if isinstance(num_layers, bool) or not isinstance(num_layers, int) or num_layers < 1:
            raise ValueError(f"num_layers must be a positive integer, not {num_layers!r}")
        channels = hidden_channels(hidden_size, rep_in.order)
        regular = rep_in.regular()
        specs = []
        rep, width = rep_in, 1
        for _ in range(num_layers):
            gates = GATES * channels
            specs += [AffineSpec(rep, regular, width, gates), AffineSpec(regular, regular, channels, gates)]  # input, state
            rep, width = regular, channels
        super().__init__(specs, cache_weight)
        self.rep_in, self.out_rep, self.out_channels = rep_in, regular, channels
        self.input_size, self.hidden_size, self.num_layers = rep_in.dim, hidden_size, num_layers
        self._held: list[th.Tensor] | None = None  # the weights every call uses inside ``assembled``

    def _init_variance(self, layer: AffineSpec) -> float:
        return GATES / (3.0 * layer.shape[0])  # every map has GATES * hidden_size rows

    def forward(
        self, x: th.Tensor, state: tuple[th.Tensor, th.Tensor] | None = None
    ) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor]]:
        """
        :param x: Input sequence (seq, batch, input_size)
        :param state: Hidden and cell states (num_layers, batch, hidden_size) each; zeros if ``None``
        :return: The last layer's hidden state at every step (seq, batch, hidden_size), and the final states
        """
        if state is None:
            zeros = x.new_zeros(self.num_layers, x.shape[1], self.hidden_size)
            state = (zeros, zeros)
        flat = self._held if self._held is not None else self._flat_weights()
        output, hidden, cell = th.lstm(x, state, flat, True, self.num_layers, 0.0, self.training, False, False)
        return output, (hidden, cell)

    def _flat_weights(self) -> list[th.Tensor]:
        """The assembled weights and biases in PyTorch's order, layer by layer: ih and hh weights, then their biases."""
        maps = self.weights()
        flat: list[th.Tensor] = []
        for (weight_ih, bias_ih), (weight_hh, bias_hh) in zip(maps[::2], maps[1::2]):
            flat += [weight_ih, weight_hh, cast(th.Tensor, bias_ih), cast(th.Tensor, bias_hh)]
        return flat

    @contextlib.contextmanager
    def assembled(self) -> Iterator[None]:
        """
        Within the block, every call uses the weights assembled on entering it: one assembly (and one backward
        through it) for a sequence stepped one call at a time, as sb3-contrib steps through episode starts.
        """
        self._held = self._flat_weights()
        try:
            yield
        finally:
            self._held = None

"""``EquivariantMLP``: equivariant affine layers and point-wise activations, all weights assembled in one gather."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_equivariant.groups import Representation
from sb3_equivariant.nn.symmetrizer import equivariant_basis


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


def _layer_basis(basis: np.ndarray) -> tuple[np.ndarray, bool]:
    """
    The block basis a layer uses, and whether its elements have disjoint supports.

    Signed-permutation representations give disjoint orbit sums (see ``equivariant_basis``); those are rescaled to
    entries of +-1, so that every free weight entry is one coefficient, exactly as in a plain layer (an optimiser step
    then moves each weight entry as much as it would move a plain layer's). Other bases stay orthonormal.
    """
    if len(basis) == 0 or ((basis != 0).sum(0) > 1).any():
        return basis, False
    return basis / np.abs(basis).max(axis=(1, 2), keepdims=True), True


def _gather_plan(basis: th.Tensor, out_channels: int, in_channels: int, offset: int) -> tuple[th.Tensor, th.Tensor]:
    """
    Flat indices into the coefficient vector and signs with ``W = take(coefficients, index) * signs`` (row-major W),
    for a disjoint-support basis of +-1 entries whose coefficients start at ``offset``, laid out (out, in, basis).
    """
    n_basis, d_out, d_in = basis.shape
    element = (basis != 0).to(th.long).argmax(0)  # (d_out, d_in): the basis element of each block entry
    sign = basis.gather(0, element[None]).squeeze(0)  # +1, -1, or 0 where no equivariant map reaches the entry
    channel = th.arange(out_channels)[:, None, None, None] * in_channels + th.arange(in_channels)[None, None, :, None]
    index = offset + channel * n_basis + element[None, :, None, :]
    signs = sign[None, :, None, :].expand(out_channels, d_out, in_channels, d_in)
    return index.reshape(-1), signs.reshape(-1)


@dataclass(frozen=True)
class _Affine:
    """Where one affine layer's coefficients sit in the flat vector, and how they become its weight and bias."""

    rep_in: Representation
    rep_out: Representation
    in_channels: int
    out_channels: int
    weight_offset: int
    n_basis: int
    bias_offset: int
    n_bias_basis: int  # 0: no bias
    sparse: bool  # weight (and bias, if any) by gather

    @property
    def shape(self) -> tuple[int, int]:
        return self.out_channels * self.rep_out.dim, self.in_channels * self.rep_in.dim


class EquivariantMLP(nn.Module):
    """
    MLP equivariant from ``rep_in`` to ``rep_out``; with the trivial group it is an ordinary MLP.

    Hidden layer i has ``hidden_units[i]`` units, i.e. ``hidden_units[i] / |G|`` channels of the regular
    representation, followed by the point-wise activation (which commutes with permutations). Without ``rep_out``
    the output is the last hidden layer (after its activation), as in SB3's ``MlpExtractor``.

    Each layer's weight is ``W = sum_k theta[:, :, k] (x) V_k`` over a basis ``V_k`` of the equivariant maps of one
    block, and its bias lies in the invariant subspace of its output. All coefficients live in one flat parameter,
    ``coefficients``; a training forward pass assembles every weight in one gather (bases with disjoint supports,
    i.e. signed-permutation representations) or an einsum per layer (other bases). Features are channel-major:
    feature ``c * dim + i`` is coordinate i of channel c.

    Without gradients the assembled weights are cached until the coefficients change (optimiser steps and
    ``load_state_dict`` bump the parameter's version counter). Writes through ``.data`` (SB3's ``polyak_update``) do
    not: pass ``cache_weight=False`` (or call ``set_weight_cache``) for modules updated that way. The cache is not
    part of the ``state_dict``.

    :param rep_in: Representation of one input channel
    :param hidden_units: Units per hidden layer (multiples of the group order)
    :param rep_out: Representation of one output channel, or ``None`` for no output layer
    :param activation_fn: Point-wise activation class
    :param in_channels: Input copies of ``rep_in``
    :param out_channels: Output copies of ``rep_out``
    :param hidden_gain: Initialisation gain of the hidden layers, see ``reset_parameters``
    :param output_gain: Initialisation gain of the output layer, see ``reset_parameters``
    :param bias: Whether the layers have (invariant) biases
    :param cache_weight: Whether gradient-free calls may reuse the assembled weights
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
        bias: bool = True,
        cache_weight: bool = True,
    ) -> None:
        super().__init__()
        self.rep_in, self.in_channels = rep_in, in_channels
        self.cache_weight = cache_weight
        self._cache: tuple[int, list[tuple[th.Tensor, th.Tensor | None]]] | None = None
        regular = rep_in.regular()
        specs = []
        rep, channels = rep_in, in_channels
        for units in hidden_units:
            width = hidden_channels(units, rep_in.order)
            specs.append((rep, regular, channels, width, hidden_gain))
            rep, channels = regular, width
        if rep_out is not None:
            specs.append((rep, rep_out, channels, out_channels, output_gain))
            rep, channels = rep_out, out_channels
        self.out_rep, self.out_channels = rep, channels
        self.in_features, self.out_features = rep_in.dim * in_channels, rep.dim * channels
        self.n_activations = len(hidden_units)
        self.activation = activation_fn()

        layers: list[_Affine] = []
        gains: list[float | None] = []
        index, signs, sizes = [], [], []
        offset = 0
        for i, (r_in, r_out, c_in, c_out, gain) in enumerate(specs):
            weight_basis, weight_sparse = _layer_basis(equivariant_basis(r_in, r_out))
            bias_basis, bias_sparse = (
                _layer_basis(equivariant_basis(r_out.trivial(), r_out)) if bias else (np.zeros((0,)), True)
            )
            layer = _Affine(
                r_in, r_out, c_in, c_out,
                weight_offset=offset, n_basis=len(weight_basis),
                bias_offset=offset + c_out * c_in * len(weight_basis), n_bias_basis=len(bias_basis),
                sparse=weight_sparse and (bias_sparse or len(bias_basis) == 0),
            )  # fmt: skip
            offset = layer.bias_offset + c_out * len(bias_basis)
            self.register_buffer(f"weight_basis{i}", th.tensor(weight_basis, dtype=th.float32), persistent=False)
            self.register_buffer(
                f"bias_basis{i}", th.tensor(bias_basis, dtype=th.float32).reshape(-1, r_out.dim, 1), persistent=False
            )
            if layer.sparse:
                for basis, off, c_in_ in (
                    (self.get_buffer(f"weight_basis{i}"), layer.weight_offset, c_in),
                    (self.get_buffer(f"bias_basis{i}"), layer.bias_offset, 1),
                ):
                    if len(basis):
                        idx, sgn = _gather_plan(basis, c_out, c_in_, off)
                        index.append(idx)
                        signs.append(sgn)
                        sizes.append(len(idx))
            layers.append(layer)
            gains.append(gain)
        self.layers = layers
        self.coefficients = nn.Parameter(th.empty(offset))
        all_signs = th.cat(signs) if signs else th.ones(0)
        self.register_buffer("gather_index", th.cat(index) if index else None, persistent=False)
        self.register_buffer("gather_signs", None if bool((all_signs == 1).all()) else all_signs, persistent=False)
        self._gather_sizes = sizes
        self.reset_parameters(gains)

    def reset_parameters(self, gains: list[float | None] | None = None) -> None:
        """
        Initialise every layer so that its assembled weight has, on average over its entries, the variance of the
        plain ``nn.Linear`` it replaces.

        :param gains: One per layer. ``None``: PyTorch's default ``nn.Linear`` init (variance ``1 / (3 fan_in)``, bias
            likewise). A number: SB3's orthogonal init with that gain (variance ``gain**2 / max(fan_in, fan_out)``,
            zero bias).
        """
        gains = gains if gains is not None else [None] * len(self.layers)
        with th.no_grad():
            for i, (layer, gain) in enumerate(zip(self.layers, gains)):
                fan_out, fan_in = layer.shape
                variance = 1.0 / (3.0 * fan_in) if gain is None else gain**2 / max(fan_in, fan_out)
                weight, bias = self._layer_coefficients(self.coefficients, i)
                # E|W|^2 = std^2 * channels * sum_k |V_k|^2 must equal variance * (number of weight entries)
                for coefficients, basis in (
                    (weight, self.get_buffer(f"weight_basis{i}")),
                    (bias, self.get_buffer(f"bias_basis{i}")),
                ):
                    norm = float(basis.square().sum())
                    if coefficients is None or coefficients.numel() == 0:
                        continue
                    if norm == 0 or (coefficients is bias and gain is not None):
                        coefficients.zero_()
                    else:
                        coefficients.normal_(0.0, math.sqrt(variance * basis[0].numel() / norm))

    def _layer_coefficients(self, flat: th.Tensor, i: int) -> tuple[th.Tensor, th.Tensor | None]:
        """Views of layer i's weight coefficients (out, in, basis) and bias coefficients (out, 1, basis) in ``flat``."""
        layer = self.layers[i]
        size = layer.out_channels * layer.in_channels * layer.n_basis
        weight = flat[layer.weight_offset : layer.weight_offset + size].view(layer.out_channels, layer.in_channels, -1)
        if layer.n_bias_basis == 0:
            return weight, None
        size = layer.out_channels * layer.n_bias_basis
        return weight, flat[layer.bias_offset : layer.bias_offset + size].view(layer.out_channels, 1, -1)

    def layer_coefficients(self, i: int) -> tuple[th.Tensor, th.Tensor | None]:
        """
        Views of layer i's coefficients in ``coefficients``: weight (out_channels, in_channels, n_basis) and bias
        (out_channels, 1, n_bias_basis) or ``None``.

        :param i: Layer index
        """
        return self._layer_coefficients(self.coefficients, i)

    def assemble(self) -> list[tuple[th.Tensor, th.Tensor | None]]:
        """Weight (out_features, in_features) and bias (out_features,) of every layer, from the current coefficients."""
        parts = iter(())
        if self.gather_index is not None:
            values = th.take(self.coefficients, self.gather_index)
            if self.gather_signs is not None:
                values = values * self.gather_signs
            parts = iter(values.split(self._gather_sizes))
        out = []
        for i, layer in enumerate(self.layers):
            if layer.sparse:
                out.append((next(parts).view(layer.shape), next(parts) if layer.n_bias_basis else None))
            else:
                out.append(self._dense(i))
        return out

    def _dense(self, i: int) -> tuple[th.Tensor, th.Tensor | None]:
        weight, bias = self._layer_coefficients(self.coefficients, i)
        shape = self.layers[i].shape
        w = th.einsum("oik,kab->oaib", weight, self.get_buffer(f"weight_basis{i}")).reshape(shape)
        if bias is None:
            return w, None
        return w, th.einsum("oik,kab->oaib", bias, self.get_buffer(f"bias_basis{i}")).reshape(shape[0])

    def assemble_dense(self) -> list[tuple[th.Tensor, th.Tensor | None]]:
        """Every layer by the einsum over its basis, whatever the fast path (a reference for tests)."""
        return [self._dense(i) for i in range(len(self.layers))]

    def weights(self) -> list[tuple[th.Tensor, th.Tensor | None]]:
        """The assembled weights and biases, from the cache when no gradient is needed and no coefficient changed."""
        coefficients = self.coefficients
        if not self.cache_weight or (coefficients.requires_grad and th.is_grad_enabled()):
            self._cache = None
            return self.assemble()
        cache = self._cache
        if cache is None or cache[0] != coefficients._version:
            with th.no_grad():
                cache = self._cache = (coefficients._version, self.assemble())
        return cache[1]

    def forward(self, x: th.Tensor) -> th.Tensor:
        activation, n_activations = self.activation, self.n_activations
        for i, (weight, bias) in enumerate(self.weights()):
            x = F.linear(x, weight, bias)
            if i < n_activations:
                x = activation(x)
        return x

    def _apply(self, fn, recurse=True):  # .to(), .double(), ...: new tensors, so the cache goes
        self._cache = None
        return super()._apply(fn, recurse)

    def extra_repr(self) -> str:
        layers = ", ".join(
            f"{a.in_channels}x{a.rep_in.name}({a.rep_in.dim})->{a.out_channels}x{a.rep_out.name}({a.rep_out.dim})"
            for a in self.layers
        )
        return f"[{layers}], coefficients={self.coefficients.numel()}"


def set_weight_cache(module: nn.Module, enabled: bool) -> None:
    """
    Turn the assembled-weight cache of every equivariant network in a module on or off.

    :param module: Any module (e.g. a target network updated through ``.data``)
    :param enabled: Whether gradient-free calls may reuse the assembled weights
    """
    for network in module.modules():
        if isinstance(network, EquivariantMLP):
            network.cache_weight = enabled
            network._cache = None

"""``EquivariantLinear``: a linear layer constrained to commute with a group, by construction."""

from __future__ import annotations

import math

import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_equivariant.groups import Representation
from sb3_equivariant.nn.symmetrizer import equivariant_basis, invariant_basis


def _gather_plan(basis: th.Tensor, out_channels: int, in_channels: int) -> tuple[th.Tensor, th.Tensor] | None:
    """
    Index and value tensors with ``W = take(coefficients, index) * values``, when every weight entry depends on at most
    one basis element (true for signed-permutation representations, whose basis elements are disjoint orbit sums);
    ``None`` otherwise. The gather is the same weight as the einsum, at a fraction of the cost per training step.
    """
    n_basis, d_out, d_in = basis.shape
    support = basis != 0
    if n_basis == 0 or bool((support.sum(0) > 1).any()):
        return None
    element = support.to(th.long).argmax(0)  # (d_out, d_in): the basis element of each block entry
    value = basis.gather(0, element[None]).squeeze(0)
    channel = th.arange(out_channels)[:, None, None, None] * in_channels + th.arange(in_channels)[None, None, :, None]
    index = channel * n_basis + element[None, :, None, :]  # (out, d_out, in, d_in)
    shape = (out_channels * d_out, in_channels * d_in)
    return index.reshape(shape), value[None, :, None, :].expand(out_channels, d_out, in_channels, d_in).reshape(shape)


class EquivariantLinear(nn.Module):
    """
    Linear map from ``in_channels`` copies of ``rep_in`` to ``out_channels`` copies of ``rep_out`` that satisfies
    ``W (I (x) F_g) = (I (x) G_g) W`` for every weight setting.

    The weight is ``W = sum_k theta[:, :, k] (x) V_k`` over an orthonormal basis ``V_k`` of the equivariant maps of one
    block, assembled with one einsum; the bias lives in the invariant subspace of ``rep_out``. Features are laid out
    channel-major: feature ``c * dim + i`` is coordinate i of channel c.

    When no gradient is needed the assembled weight is cached and reused until a coefficient changes (optimiser steps
    and ``load_state_dict`` bump the parameters' version counters). Writes through ``.data`` (SB3's ``polyak_update``)
    do not: set ``cache_weight=False`` on layers updated that way. The cache is not part of the ``state_dict``.

    :param rep_in: Representation of one input channel
    :param rep_out: Representation of one output channel, of the same group
    :param in_channels: Number of input copies of ``rep_in``
    :param out_channels: Number of output copies of ``rep_out``
    :param bias: Whether to add an (invariant) bias
    :param gain: Initialisation gain, see ``reset_parameters``
    :param cache_weight: Whether gradient-free calls may reuse the assembled weight
    """

    def __init__(
        self,
        rep_in: Representation,
        rep_out: Representation,
        in_channels: int = 1,
        out_channels: int = 1,
        bias: bool = True,
        gain: float | None = None,
        cache_weight: bool = True,
    ) -> None:
        super().__init__()
        self.rep_in, self.rep_out = rep_in, rep_out
        self.in_channels, self.out_channels = in_channels, out_channels
        self.in_features = in_channels * rep_in.dim
        self.out_features = out_channels * rep_out.dim
        self.cache_weight = cache_weight
        basis = th.tensor(equivariant_basis(rep_in, rep_out), dtype=th.float32)
        self.register_buffer("basis", basis, persistent=False)
        self.coefficients = nn.Parameter(th.empty(out_channels, in_channels, basis.shape[0]))
        self._register_plan("weight", _gather_plan(basis, out_channels, in_channels))
        self.bias_coefficients: nn.Parameter | None = None
        if bias:
            bias_basis = th.tensor(invariant_basis(rep_out), dtype=th.float32)
            self.register_buffer("bias_basis", bias_basis, persistent=False)
            self.bias_coefficients = nn.Parameter(th.empty(out_channels, bias_basis.shape[0]))
            self._register_plan("bias", _gather_plan(bias_basis[:, :, None], out_channels, 1))
        self._cache: tuple[tuple, th.Tensor, th.Tensor | None] | None = None
        self.reset_parameters(gain)

    def _register_plan(self, name: str, plan: tuple[th.Tensor, th.Tensor] | None) -> None:
        index, values = plan if plan is not None else (None, None)
        self.register_buffer(f"{name}_index", index, persistent=False)
        self.register_buffer(f"{name}_values", values, persistent=False)

    def reset_parameters(self, gain: float | None = None) -> None:
        """
        Initialise the coefficients so that the assembled weight has, on average over its entries, the variance of
        the plain ``nn.Linear`` it replaces.

        :param gain: ``None``: PyTorch's default ``nn.Linear`` init (variance ``1 / (3 fan_in)``, bias likewise).
            A number: SB3's orthogonal init with that gain (variance ``gain**2 / max(fan_in, fan_out)``, zero bias).
        """
        n_basis = self.basis.shape[0]
        block = self.rep_in.dim * self.rep_out.dim
        if gain is None:
            variance = 1.0 / (3.0 * self.in_features)
        else:
            variance = gain**2 / max(self.in_features, self.out_features)
        with th.no_grad():
            # E|W|^2 = std^2 * n_basis * out_channels * in_channels must equal variance * out_features * in_features
            std = math.sqrt(variance * block / n_basis) if n_basis else 0.0
            self.coefficients.normal_(0.0, std)
            if self.bias_coefficients is not None:
                if gain is None and self.bias_coefficients.shape[1]:
                    bias_std = math.sqrt(self.rep_out.dim / (3.0 * self.in_features * self.bias_coefficients.shape[1]))
                    self.bias_coefficients.normal_(0.0, bias_std)
                else:
                    self.bias_coefficients.zero_()

    def assemble(self) -> tuple[th.Tensor, th.Tensor | None]:
        """The weight (out_features, in_features) and bias (out_features,) given by the current coefficients."""
        if self.weight_index is not None:
            weight = th.take(self.coefficients, self.weight_index) * self.weight_values
        else:
            weight = th.einsum("oik,kab->oaib", self.coefficients, self.basis).reshape(self.out_features, self.in_features)
        bias = None
        if self.bias_coefficients is not None:
            if self.bias_index is not None:
                bias = th.take(self.bias_coefficients, self.bias_index[:, 0]) * self.bias_values[:, 0]
            else:
                bias = (self.bias_coefficients @ self.bias_basis).reshape(self.out_features)
        return weight, bias

    def assemble_dense(self) -> tuple[th.Tensor, th.Tensor | None]:
        """The weight and bias by the dense einsum over the basis, whatever the fast path (a reference for tests)."""
        weight = th.einsum("oik,kab->oaib", self.coefficients, self.basis).reshape(self.out_features, self.in_features)
        bias = None if self.bias_coefficients is None else (self.bias_coefficients @ self.bias_basis).reshape(-1)
        return weight, bias

    def _state_key(self) -> tuple:
        params = [p for p in (self.coefficients, self.bias_coefficients) if p is not None]
        return tuple((p._version, p.data_ptr(), p.dtype, p.device) for p in params)

    def weight_and_bias(self) -> tuple[th.Tensor, th.Tensor | None]:
        """The assembled weight and bias, from the cache when no gradient is needed and no coefficient changed."""
        if not self.cache_weight or (th.is_grad_enabled() and self.coefficients.requires_grad):
            self._cache = None
            return self.assemble()
        key = self._state_key()
        if self._cache is None or self._cache[0] != key:
            with th.no_grad():
                weight, bias = self.assemble()
            self._cache = (key, weight, bias)
        return self._cache[1], self._cache[2]

    def forward(self, x: th.Tensor) -> th.Tensor:
        weight, bias = self.weight_and_bias()
        return F.linear(x, weight, bias)

    def extra_repr(self) -> str:
        return (
            f"{self.in_channels}x{self.rep_in.name}({self.rep_in.dim}) -> {self.out_channels}x{self.rep_out.name}"
            f"({self.rep_out.dim}), basis={self.basis.shape[0]}, bias={self.bias_coefficients is not None}"
        )


def set_weight_cache(module: nn.Module, enabled: bool) -> None:
    """
    Turn the assembled-weight cache of every ``EquivariantLinear`` in a module on or off.

    :param module: Any module (e.g. a target network updated through ``.data``)
    :param enabled: Whether gradient-free calls may reuse the assembled weight
    """
    for layer in module.modules():
        if isinstance(layer, EquivariantLinear):
            layer.cache_weight = enabled
            layer._cache = None

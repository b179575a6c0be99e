"""``EquivariantMaps``: a set of equivariant affine maps whose coefficients share one flat parameter."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch as th
from torch import nn

from sb3_equivariant.groups import Representation
from sb3_equivariant.nn.symmetrizer import equivariant_basis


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


class _Snapshot:
    """
    The values a tensor had, to tell whether it still has them: one byte comparison of its memory on the CPU (cheaper
    than ``torch.equal``'s dispatch at a policy's sizes), ``torch.equal`` elsewhere. A tensor replaced
    (``param.data = ...``) has another address and never compares equal.

    :param tensor: The tensor
    """

    def __init__(self, tensor: th.Tensor) -> None:
        tensor = tensor.detach()
        self.key = (tensor.data_ptr(), tensor.shape, tensor.dtype, tensor.device)
        self.view = tensor.numpy() if tensor.device.type == "cpu" and tensor.is_contiguous() else None
        self.values = self.view.tobytes() if self.view is not None else tensor.clone()

    def same(self, tensor: th.Tensor) -> bool:
        tensor = tensor.detach()
        if (tensor.data_ptr(), tensor.shape, tensor.dtype, tensor.device) != self.key:
            return False
        return self.view.tobytes() == self.values if self.view is not None else th.equal(self.values, tensor)


def _combine(coefficients: th.Tensor, basis: th.Tensor) -> th.Tensor:
    """
    ``sum_k coefficients[o, i, k] basis[k, a, b]`` laid out (o, a, i, b): ``einsum("oik,kab->oaib")`` as one matmul,
    which skips einsum's Python-side planning (about half the time of these small products).
    """
    o, i, k = coefficients.shape
    _, a, b = basis.shape
    return (coefficients.reshape(o * i, k) @ basis.reshape(k, a * b)).view(o, i, a, b).transpose(1, 2)


@dataclass(frozen=True)
class AffineSpec:
    """
    One equivariant affine map, from ``in_channels`` copies of ``rep_in`` to ``out_channels`` copies of ``rep_out``.

    :param rep_in: Representation of one input channel
    :param rep_out: Representation of one output channel, of the same group
    :param in_channels: Input copies of ``rep_in``
    :param out_channels: Output copies of ``rep_out``
    :param gain: Initialisation gain, see ``EquivariantMaps.reset_parameters``
    :param bias: Whether the map has an (invariant) bias
    """

    rep_in: Representation
    rep_out: Representation
    in_channels: int = 1
    out_channels: int = 1
    gain: float | None = None
    bias: bool = True

    @property
    def shape(self) -> tuple[int, int]:
        return self.out_channels * self.rep_out.dim, self.in_channels * self.rep_in.dim


@dataclass(frozen=True)
class _Affine(AffineSpec):
    """Where one map's coefficients sit in the flat vector, and how they become its weight and bias."""

    weight_offset: int = 0
    n_basis: int = 0
    bias_offset: int = 0
    n_bias_basis: int = 0  # 0: no bias
    sparse: bool = True  # weight (and bias, if any) by gather


class EquivariantMaps(nn.Module):
    """
    Equivariant affine maps ``x -> W x + b`` with ``W (I (x) F_g) = (I (x) G_g) W`` and ``b`` invariant, for every
    coefficient setting; with the trivial group they are ordinary ``nn.Linear`` maps.

    Each map's weight is ``W = sum_k theta[:, :, k] (x) V_k`` over a basis ``V_k`` of the equivariant maps of one
    block, and its bias lies in the invariant subspace of its output. All coefficients of all maps live in one flat
    parameter, ``coefficients``; a training forward pass assembles every weight in one gather (bases with disjoint
    supports, i.e. signed-permutation representations) or an einsum per map (other bases). Features are
    channel-major: feature ``c * dim + i`` is coordinate i of channel c.

    Without gradients the assembled weights are cached, together with a copy of the coefficients they were assembled
    from; every call compares the coefficients with that copy (one byte comparison), so any write (an optimiser step,
    ``load_state_dict``, SB3's ``load_from_vector``, ``vector_to_parameters``, ``.data`` writes, a replaced
    ``.data``) is seen and the weights are assembled again. Modules whose coefficients change before every call (target
    networks under ``polyak_update``) gain nothing from the cache: pass ``cache_weight=False`` (or call
    ``set_weight_cache``). The cache is not part of the ``state_dict``.

    :param specs: The maps
    :param cache_weight: Whether gradient-free calls may reuse the assembled weights
    """

    def __init__(self, specs: list[AffineSpec], cache_weight: bool = True) -> None:
        super().__init__()
        self.cache_weight = cache_weight
        self._cache: tuple[_Snapshot, list[tuple[th.Tensor, th.Tensor | None]]] | None = None
        layers: list[_Affine] = []
        index, signs, sizes = [], [], []
        offset = 0
        for i, spec in enumerate(specs):
            r_in, r_out, c_in, c_out = spec.rep_in, spec.rep_out, spec.in_channels, spec.out_channels
            if r_in.order == 1:  # the trivial group: one channel per feature lays the coefficients out as the weights
                r_in, r_out, c_in, c_out = r_in.trivial(), r_out.trivial(), c_in * r_in.dim, c_out * r_out.dim
            weight_basis, weight_sparse = _layer_basis(equivariant_basis(r_in, r_out))
            bias_basis, bias_sparse = (
                _layer_basis(equivariant_basis(r_out.trivial(), r_out)) if spec.bias else (np.zeros((0,)), True)
            )
            layer = _Affine(
                r_in, r_out, c_in, c_out, spec.gain, spec.bias,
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
        self.layers = layers
        self.coefficients = nn.Parameter(th.empty(offset))
        all_index = th.cat(index) if index else None
        all_signs = th.cat(signs) if signs else th.ones(0)
        # the trivial group: the coefficients are the weights, in order, and no gather is needed
        self._identity_plan = all_index is not None and th.equal(all_index, th.arange(offset)) and bool((all_signs == 1).all())
        if self._identity_plan:
            all_index = None
        self.register_buffer("gather_index", all_index, persistent=False)
        self.register_buffer("gather_signs", None if bool((all_signs == 1).all()) else all_signs, persistent=False)
        self._gather_sizes = sizes
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """
        Initialise every map so that its assembled weight has, on average over its entries, the variance of the
        plain ``nn.Linear`` it replaces. Gain ``None``: PyTorch's default ``nn.Linear`` init (variance
        ``1 / (3 fan_in)``, bias likewise). A number: SB3's orthogonal init with that gain (variance
        ``gain**2 / max(fan_in, fan_out)``, zero bias).
        """
        with th.no_grad():
            for i, layer in enumerate(self.layers):
                gain = layer.gain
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
        if self._identity_plan:
            parts = iter(self.coefficients.split(self._gather_sizes))
        elif self.gather_index is not None:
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
        w = _combine(weight, self.get_buffer(f"weight_basis{i}")).reshape(shape)
        if bias is None:
            return w, None
        return w, _combine(bias, self.get_buffer(f"bias_basis{i}")).reshape(shape[0])

    def assemble_dense(self) -> list[tuple[th.Tensor, th.Tensor | None]]:
        """Every layer as the sum over its basis (``_combine``), whatever the fast path (a reference for tests)."""
        return [self._dense(i) for i in range(len(self.layers))]

    def weights(self) -> list[tuple[th.Tensor, th.Tensor | None]]:
        """The assembled weights and biases, from the cache when no gradient is needed and no coefficient changed."""
        coefficients = self.coefficients
        if not self.cache_weight or (coefficients.requires_grad and th.is_grad_enabled()):
            self._cache = None
            return self.assemble()
        cache = self._cache
        if cache is None or not cache[0].same(coefficients):
            with th.no_grad():
                cache = self._cache = (_Snapshot(coefficients), self.assemble())
        return cache[1]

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
        if isinstance(network, EquivariantMaps):
            network.cache_weight = enabled
            network._cache = None

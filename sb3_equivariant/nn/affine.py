"""``EquivariantMaps``: a set of equivariant affine maps whose coefficients share one flat parameter."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, cast, overload

import numpy as np
import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_equivariant.groups import Representation
from sb3_equivariant.nn.symmetrizer import SparseBasis, equivariant_basis, sparse_basis


def _layer_basis(rep_in: Representation, rep_out: Representation) -> SparseBasis | np.ndarray:
    """
    The block basis a layer uses: disjoint supports (``SparseBasis``) whenever the basis has them, otherwise the
    orthonormal array (K, d_out, d_in).

    Signed-permutation representations give orbit sums with entries +-1, so that every free weight entry is one
    coefficient, exactly as in a plain layer (an optimiser step then moves each weight entry as much as it would move
    a plain layer's). Another basis with disjoint supports is rescaled to a largest entry of 1 per element.
    """
    sparse = sparse_basis(rep_in, rep_out)
    if sparse is not None:
        return sparse
    basis = equivariant_basis(rep_in, rep_out)
    if len(basis) == 0 or ((basis != 0).sum(0) > 1).any():
        return basis
    basis = basis / np.abs(basis).max(axis=(1, 2), keepdims=True)
    element = (basis != 0).argmax(0)
    return SparseBasis(element, np.take_along_axis(basis, element[None], 0)[0], len(basis))


def _stack_plan(basis: SparseBasis, in_channels: int) -> tuple[th.Tensor, th.Tensor | None] | None:
    """
    For a block whose every row holds each coefficient once (the output is the regular representation: row a is the
    first row moved by the element that takes 0 to a), the input gather that gives ``W x`` as one product with the
    coefficients: ``(W x)[o, a] = sum_{i, k} theta[o, i, k] X[a, i, k]`` with ``X[a, i, k] = value * x[i, source]``.
    Indices over (d_out, in_channels, basis) into the input features and the values (d_out, 1, basis), or ``None``
    (values all 1); ``None`` for other blocks.
    """
    d_in = basis.element.shape[1]
    if basis.size != d_in or (basis.value == 0).any():
        return None
    source = np.argsort(basis.element, axis=1)  # source[a, k]: the input coordinate of row a with coefficient k
    if not (np.take_along_axis(basis.element, source, axis=1) == np.arange(d_in)).all():
        return None
    index = th.arange(in_channels)[None, :, None] * d_in + th.tensor(source, dtype=th.long)[:, None, :]
    value = np.take_along_axis(basis.value, source, axis=1)
    return index.reshape(-1), None if (value == 1).all() else th.tensor(value, dtype=th.float32)[:, None, :]


def _gather_index(basis: SparseBasis, in_channels: int) -> th.Tensor:
    """
    Indices into one output channel's coefficients (in_channels, basis) that lay out its rows of the weight,
    (d_out, in_channels, d_in) row-major: entry (a, i, b) takes coefficient ``(i, element[a, b])``.
    """
    element = th.tensor(basis.element, dtype=th.long)
    index = th.arange(in_channels)[None, :, None] * basis.size + element[:, None, :]
    return index.reshape(-1)


def _gather_plan(basis: SparseBasis, out_channels: int, in_channels: int, offset: int) -> tuple[th.Tensor, th.Tensor]:
    """
    Flat indices into the coefficient vector and values with ``W = coefficients[index] * values`` (row-major
    W), for a layer whose coefficients start at ``offset``, laid out (out, in, basis): each output channel's
    ``_gather_index``, moved to its coefficients.
    """
    rows = _gather_index(basis, in_channels)
    index = offset + th.arange(out_channels)[:, None] * (in_channels * basis.size) + rows[None, :]
    values = th.tensor(basis.value, dtype=th.float32)[:, None, :].expand(-1, in_channels, -1).reshape(1, -1)
    return index.reshape(-1), values.expand(out_channels, -1).reshape(-1)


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
        if self.view is not None:
            return self.view.tobytes() == self.values
        assert isinstance(self.values, th.Tensor)  # off the CPU the snapshot is a copy
        return th.equal(self.values, tensor)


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
        """The weight's shape, ``(out_channels * rep_out.dim, in_channels * rep_in.dim)``."""
        return self.out_channels * self.rep_out.dim, self.in_channels * self.rep_in.dim


#: Weights of at least this many entries are gathered on their own, with an index the size of one output channel's
#: rows; smaller ones share the network's one gather (an index as large as the weights, but one operation for all).
LARGE_WEIGHT = 1 << 16


@dataclass(frozen=True)
class _Affine(AffineSpec):
    """
    Where one map's coefficients sit in the flat vector, and how they become its weight and bias: ``assembly`` is
    ``"view"`` (the coefficients are the weight, in order: the trivial group), ``"shared"`` (in the network's one
    gather), ``"own"`` (a gather of its own) or ``"dense"`` (a product with the basis).
    """

    weight_offset: int = 0
    n_basis: int = 0
    bias_offset: int = 0
    n_bias_basis: int = 0  # 0: no bias
    assembly: str = "dense"
    stacked: bool = False  # with gradients: one product of the coefficients with the gathered input (see _stack_plan)


def _block_norm(basis: SparseBasis | np.ndarray) -> tuple[float, int]:
    """``sum_k |V_k|^2`` and the number of entries of one block."""
    if isinstance(basis, SparseBasis):
        return float(np.square(basis.value).sum()), basis.value.size
    return float(np.square(basis).sum()), basis[0].size if len(basis) else 0


def _size(basis: SparseBasis | np.ndarray | None) -> int:
    return 0 if basis is None else basis.size if isinstance(basis, SparseBasis) else len(basis)


def _assembly(bases: tuple[SparseBasis | np.ndarray, ...], entries: int) -> tuple[str, list[SparseBasis]]:
    """
    How a map whose weight (and bias) have these bases is assembled (see ``_Affine``), and the bases when all of them
    have disjoint supports (else none).

    :param bases: The weight's basis, and the bias's if the map has a bias
    :param entries: Entries of the map's weight
    """
    sparse = [basis for basis in bases if isinstance(basis, SparseBasis) and basis.size]
    if len(sparse) < len(bases):
        return "dense", []
    if all((basis.value == 1).all() and basis.value.size == 1 for basis in sparse):
        return "view", sparse
    return ("shared" if entries < LARGE_WEIGHT else "own"), sparse


def _dense_product(coefficients: th.Tensor, basis: SparseBasis | np.ndarray) -> th.Tensor:
    """``_combine`` of coefficients with a basis given as disjoint supports or as an array."""
    dense = basis.dense() if isinstance(basis, SparseBasis) else basis
    return _combine(coefficients, th.tensor(dense, dtype=coefficients.dtype, device=coefficients.device))


class EquivariantMaps(nn.Module):
    """
    Equivariant affine maps ``x -> W x + b`` with ``W (I (x) F_g) = (I (x) G_g) W`` and ``b`` invariant, for every
    coefficient setting; with the trivial group they are ordinary ``nn.Linear`` maps.

    Each map's weight is ``W = sum_k theta[:, :, k] (x) V_k`` over a basis ``V_k`` of the equivariant maps of one
    block, and its bias lies in the invariant subspace of its output. All coefficients of all maps live in one flat
    parameter, ``coefficients``. Bases with disjoint supports (signed-permutation representations: parameter
    sharing) make each weight a gather of the coefficients: one gather for all weights below ``LARGE_WEIGHT``
    entries, and for each larger one a gather with an index the size of one output channel's rows. With the trivial
    group the weights are views of the coefficients; other bases need one product with the basis. In a pass that
    needs gradients, a large map into the regular representation assembles no weight at all: it is one product of its
    coefficients with a gather of its input (``_stack_plan``). Features are channel-major: feature ``c * dim + i`` is
    coordinate i of channel c.

    Without gradients the assembled weights are cached, together with a copy of the coefficients they were assembled
    from; every call compares the coefficients with that copy (one byte comparison), so any write (an optimiser step,
    ``load_state_dict``, SB3's ``load_from_vector``, ``vector_to_parameters``, ``.data`` writes, a replaced
    ``.data``) is seen and the weights are assembled again. Modules whose coefficients change before every call (target
    networks under ``polyak_update``) gain nothing from the cache: pass ``cache_weight=False`` (or call
    ``set_weight_cache``). The cache is not part of the ``state_dict``.

    :param specs: The maps
    :param cache_weight: Whether gradient-free calls may reuse the assembled weights
    """

    shared_index: th.Tensor | None
    shared_values: th.Tensor | None

    def __init__(self, specs: list[AffineSpec], cache_weight: bool = True) -> None:
        super().__init__()
        self.cache_weight = cache_weight
        self._cache: tuple[_Snapshot, list[tuple[th.Tensor, th.Tensor | None]]] | None = None
        self._bases: list[tuple[SparseBasis | np.ndarray, SparseBasis | np.ndarray | None]] = []
        self._part_sizes: list[int] = []  # the weight and bias coefficients of each layer, in order
        layers: list[_Affine] = []
        shared_index: list[th.Tensor] = []
        shared_values: list[th.Tensor] = []
        self._shared_sizes: list[int] = []
        offset = 0
        for i, spec in enumerate(specs):
            r_in, r_out, c_in, c_out = spec.rep_in, spec.rep_out, spec.in_channels, spec.out_channels
            if r_in.order == 1:  # the trivial group: one channel per feature lays the coefficients out as the weights
                r_in, r_out, c_in, c_out = r_in.trivial(), r_out.trivial(), c_in * r_in.dim, c_out * r_out.dim
            weight_basis = _layer_basis(r_in, r_out)
            bias_basis = _layer_basis(r_out.trivial(), r_out) if spec.bias else None
            n_basis, n_bias = _size(weight_basis), _size(bias_basis)
            bases = (weight_basis, bias_basis) if n_bias and bias_basis is not None else (weight_basis,)
            assembly, sparse = _assembly(bases, c_out * r_out.dim * c_in * r_in.dim)
            plan = _stack_plan(sparse[0], c_in) if assembly == "own" else None
            stacked = plan is not None and (not n_bias or (sparse[1].size == 1 and bool((sparse[1].value == 1).all())))
            if stacked and plan is not None:
                self.register_buffer(f"stack_index{i}", plan[0], persistent=False)
                self.register_buffer(f"stack_value{i}", plan[1], persistent=False)
            layer = _Affine(
                r_in,
                r_out,
                c_in,
                c_out,
                spec.gain,
                spec.bias,
                weight_offset=offset,
                n_basis=n_basis,
                bias_offset=offset + c_out * c_in * n_basis,
                n_bias_basis=n_bias,
                assembly=assembly,
                stacked=stacked,
            )
            if assembly == "shared":
                for basis, channels, start in zip(sparse, (c_in, 1), (offset, layer.bias_offset)):
                    index, values = _gather_plan(basis, c_out, channels, start)
                    shared_index.append(index)
                    shared_values.append(values)
                    self._shared_sizes.append(len(index))
            else:
                self._keep_bases(i, assembly, bases, sparse, c_in)
            offset = layer.bias_offset + c_out * n_bias
            self._part_sizes += [c_out * c_in * n_basis, c_out * n_bias]
            layers.append(layer)
            self._bases.append((weight_basis, bias_basis))
        self.layers = layers
        self.coefficients = nn.Parameter(th.empty(offset))
        values = th.cat(shared_values) if shared_values else th.ones(0)
        self.register_buffer("shared_index", th.cat(shared_index) if shared_index else None, persistent=False)
        self.register_buffer("shared_values", None if bool((values == 1).all()) else values, persistent=False)
        self._split = any(layer.assembly != "shared" for layer in layers)  # some layer reads its own coefficient parts
        self.reset_parameters()

    def _keep_bases(
        self, i: int, assembly: str, bases: tuple[SparseBasis | np.ndarray, ...], sparse: list[SparseBasis], in_channels: int
    ) -> None:
        """
        The buffers layer i's own assembly reads: its gather indices and values (``"own"``) or its dense bases
        (``"dense"``), of the weight and the bias.

        :param i: The layer
        :param assembly: How it is assembled (see ``_Affine``)
        :param bases: The weight's basis, and the bias's if the map has a bias
        :param sparse: The same bases, if they have disjoint supports
        :param in_channels: The layer's input channels (one for the bias)
        """
        if assembly == "own":
            for part, support, channels in zip(("weight", "bias"), sparse, (in_channels, 1)):
                self.register_buffer(f"{part}_index{i}", _gather_index(support, channels), persistent=False)
                value = None if (support.value == 1).all() else th.tensor(support.value, dtype=th.float32)[:, None, :]
                self.register_buffer(f"{part}_value{i}", value, persistent=False)
        elif assembly == "dense":
            for part, basis in zip(("weight", "bias"), bases):
                dense = basis.dense() if isinstance(basis, SparseBasis) else basis
                self.register_buffer(f"{part}_basis{i}", th.tensor(dense, dtype=th.float32), persistent=False)

    @property
    def plain(self) -> bool:
        """Whether every weight and bias is a view of ``coefficients`` (the trivial group): nothing to assemble."""
        return all(layer.assembly == "view" for layer in self.layers)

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
                for coefficients, basis in zip((weight, bias), self._bases[i]):
                    if coefficients is None or basis is None or coefficients.numel() == 0:
                        continue
                    norm, entries = _block_norm(basis)
                    if norm == 0 or (coefficients is bias and gain is not None):
                        coefficients.zero_()
                    else:
                        coefficients.normal_(0.0, math.sqrt(variance * entries / norm))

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
        return self._assemble(skip_stacked=False)[0]

    @overload
    def _assemble(
        self, skip_stacked: Literal[False]
    ) -> tuple[list[tuple[th.Tensor, th.Tensor | None]], tuple[th.Tensor, ...]]: ...

    @overload
    def _assemble(
        self, skip_stacked: bool
    ) -> tuple[list[tuple[th.Tensor, th.Tensor | None] | None], tuple[th.Tensor, ...]]: ...

    def _assemble(
        self, skip_stacked: bool
    ) -> tuple[Sequence[tuple[th.Tensor, th.Tensor | None] | None], tuple[th.Tensor, ...]]:
        """
        Every layer's weight and bias (``None`` for stacked layers if ``skip_stacked``), and the coefficients split into
        each layer's weight and bias parts (empty if no layer needed them).
        """
        shared = iter(())
        if self.shared_index is not None:
            values = th.index_select(self.coefficients, 0, self.shared_index)  # faster than take, both ways
            if self.shared_values is not None:
                values = values.mul_(self.shared_values)  # in place: the gather's backward does not read its output
            shared = iter(values.split(self._shared_sizes))
        parts: tuple[th.Tensor, ...] = ()
        if self._split:
            parts = self.coefficients.split(self._part_sizes)
        out: list[tuple[th.Tensor, th.Tensor | None] | None] = []
        for i, layer in enumerate(self.layers):
            rows, cols = layer.shape
            if layer.assembly == "shared":
                out.append((next(shared).view(rows, cols), next(shared) if layer.n_bias_basis else None))
                continue
            if skip_stacked and layer.stacked:
                out.append(None)
                continue
            weight, bias = parts[2 * i], parts[2 * i + 1]
            o, c_in = layer.out_channels, layer.in_channels
            if layer.assembly == "view":
                out.append((weight.view(rows, cols), bias.view(rows) if layer.n_bias_basis else None))
                continue
            w = self._assembled(i, "weight", weight.view(o, c_in, layer.n_basis), rows, cols)
            if layer.n_bias_basis:
                out.append((w, self._assembled(i, "bias", bias.view(o, 1, layer.n_bias_basis), rows, 1).view(rows)))
            else:
                out.append((w, None))
        return out, parts

    def _assembled(self, i: int, part: str, coefficients: th.Tensor, rows: int, cols: int) -> th.Tensor:
        """A weight or bias of layer i from its coefficients (out, in, basis): its own gather, or a product with the basis."""
        index = self._buffers.get(f"{part}_index{i}")
        if index is None:
            return _combine(coefficients, self.get_buffer(f"{part}_basis{i}")).reshape(rows, cols)
        o = coefficients.shape[0]
        assembled = th.index_select(coefficients.reshape(o, -1), 1, index)
        value = self._buffers[f"{part}_value{i}"]
        if value is not None:
            assembled = assembled.view(o, value.shape[0], -1, value.shape[2]).mul_(value)
        return assembled.view(rows, cols)

    def assemble_dense(self) -> list[tuple[th.Tensor, th.Tensor | None]]:
        """Every layer as the sum over its dense basis (``_combine``), whatever the fast path (a reference for tests)."""
        out: list[tuple[th.Tensor, th.Tensor | None]] = []
        for i, layer in enumerate(self.layers):
            weight, bias = self._layer_coefficients(self.coefficients, i)
            weight_basis, bias_basis = self._bases[i]
            rows, cols = layer.shape
            dense_weight = _dense_product(weight, weight_basis).reshape(rows, cols)
            if bias is None or bias_basis is None:
                out.append((dense_weight, None))
            else:
                out.append((dense_weight, _dense_product(bias, bias_basis).reshape(rows, 1).view(-1)))
        return out

    def apply_maps(self, x: th.Tensor, activation: nn.Module | None = None, n_activations: int = 0) -> th.Tensor:
        """
        The maps one after the other, the first ``n_activations`` followed by ``activation``: with the cached weights
        when no gradient is needed, otherwise with the weights assembled now and stacked layers as one product with
        their gathered input (no weight assembled: their backward pass is two products, as a plain layer's).

        :param x: Input features (..., in_features)
        :param activation: Point-wise activation
        :param n_activations: How many maps, from the first, are followed by the activation
        """
        weights: Sequence[tuple[th.Tensor, th.Tensor | None] | None]
        parts: tuple[th.Tensor, ...]
        if self._caching():
            weights, parts = self._cached(), ()
        else:
            self._cache = None
            weights, parts = self._assemble(skip_stacked=True)
        for i, weight_and_bias in enumerate(weights):
            if weight_and_bias is None:
                x = self._stacked(i, x, parts[2 * i], parts[2 * i + 1])
            else:
                x = F.linear(x, *weight_and_bias)
            if i < n_activations:
                assert activation is not None, "maps followed by an activation need one"
                x = activation(x)
        return x

    def _stacked(self, i: int, x: th.Tensor, weight: th.Tensor, bias: th.Tensor) -> th.Tensor:
        """Layer i as one product of its coefficients with its gathered input (see ``_stack_plan``)."""
        layer = self.layers[i]
        rows, cols = layer.shape
        d_out, o = layer.rep_out.dim, layer.out_channels
        lead = x.shape[:-1]
        x = x.reshape(-1, cols)
        n = x.shape[0]
        gathered = th.index_select(x, 1, cast(th.Tensor, self._buffers[f"stack_index{i}"]))  # registered as a tensor
        value = self._buffers[f"stack_value{i}"]
        if value is not None:
            gathered = gathered.view(n, d_out, layer.in_channels, -1).mul_(value)
        y = F.linear(gathered.view(n * d_out, -1), weight.view(o, -1), bias if layer.n_bias_basis else None)
        return y.view(n, d_out, o).transpose(1, 2).reshape(*lead, rows)

    def _caching(self) -> bool:
        """Whether this call may use the cached weights: the cache is on and no gradient of the coefficients is needed."""
        return self.cache_weight and not (self.coefficients.requires_grad and th.is_grad_enabled())

    def weights(self) -> list[tuple[th.Tensor, th.Tensor | None]]:
        """The assembled weights and biases, from the cache when no gradient is needed and no coefficient changed."""
        if not self._caching():
            self._cache = None
            return self.assemble()
        return self._cached()

    def _cached(self) -> list[tuple[th.Tensor, th.Tensor | None]]:
        """The cached weights, assembled again if the coefficients differ from those they were assembled from."""
        coefficients = self.coefficients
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

"""``EquivariantMaps``: a set of equivariant affine maps whose coefficients share one flat parameter."""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Literal, cast, overload

import numpy as np
import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_equivariant.groups import Representation
from sb3_equivariant.groups.symmetrizer import SparseBasis, equivariant_basis, sparse_basis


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


class Coefficients(nn.Parameter):
    """
    A network's flat coefficient vector: an ``nn.Parameter`` whose every write can be seen without reading it.

    In-place writes advance the tensor's version counter (``_version``): optimiser steps, ``load_state_dict``, writes
    under ``torch.no_grad()`` or through ``detach()``. Writes through ``.data`` would not, as ``.data`` is a tensor of
    its own version; here ``.data`` is ``detach()``, which shares the counter (so also a ``.data`` kept and written
    later is seen), and replacing ``.data`` (``vector_to_parameters``, SB3's ``load_from_vector``) advances
    ``generation``. Writes that bypass torch (into a NumPy view of the memory) are not seen. As with any in-place write
    of a tensor that a graph saved, autograd refuses a backward pass after a ``.data`` write made since its forward.
    """

    generation: int = 0

    @property
    def data(self) -> th.Tensor:
        return self.detach()

    @data.setter
    def data(self, value: th.Tensor) -> None:
        _TENSOR_DATA.__set__(self, value)
        self.generation = self.generation + 1


_TENSOR_DATA: Any = th._C.TensorBase.__dict__["data"]  # the tensor's own ``.data`` descriptor


def may_reuse(enabled: bool, *free: th.Tensor | None) -> bool:
    """
    Whether a call may reuse what was assembled from ``free`` tensors (``None`` ones skipped): the cache is
    ``enabled``, every one is a ``Coefficients`` (whose writes ``write_state`` sees) and none needs a gradient.
    """
    if not enabled:
        return False
    grad = th.is_grad_enabled()  # every forward pass asks: no lists built
    return all(t is None or (isinstance(t, Coefficients) and not (grad and t.requires_grad)) for t in free)


def write_state(coefficients: th.Tensor) -> tuple[int, int, int]:
    """What changes with every write of ``Coefficients``: its generation, version and memory address."""
    return cast(Coefficients, coefficients).generation, coefficients._version, coefficients.data_ptr()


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

    @functools.cached_property
    def shape(self) -> tuple[int, int]:  # read on every assembly: worked out once
        return super().shape


def _block_norm(basis: SparseBasis | np.ndarray) -> tuple[float, int]:
    """``sum_k |V_k|^2`` and the number of entries of one block."""
    if isinstance(basis, SparseBasis):
        return float(np.square(basis.value).sum()), basis.value.size
    return float(np.square(basis).sum()), basis[0].size if len(basis) else 0


def _size(basis: SparseBasis | np.ndarray | None) -> int:
    return 0 if basis is None else basis.size if isinstance(basis, SparseBasis) else len(basis)


def _dense(basis: SparseBasis | np.ndarray) -> np.ndarray:
    """A basis given as disjoint supports or as an array, as the array (K, d_out, d_in)."""
    return basis.dense() if isinstance(basis, SparseBasis) else basis


def _dense_product(coefficients: th.Tensor, basis: SparseBasis | np.ndarray) -> th.Tensor:
    """``_combine`` of coefficients with a basis given as disjoint supports or as an array."""
    return _combine(coefficients, th.tensor(_dense(basis), dtype=coefficients.dtype, device=coefficients.device))


def _gather_value(support: SparseBasis) -> th.Tensor | None:
    """The values (d_out, 1, d_in) a gather multiplies with, ``None`` when all are 1."""
    return None if (support.value == 1).all() else th.tensor(support.value, dtype=th.float32)[:, None, :]


class _Assembly:
    """
    How one map's weight and bias come from its coefficients (``_Affine.assembly`` names it). Its tensors (gather
    indices, bases) are buffers of the network, which move with it and are not part of its ``state_dict``; the network
    keeps ``tensors`` pointing at them. Not a module: ``train()``, which SB3 calls on every ``predict``, has one module
    less to visit per map.
    """

    name = ""

    def __init__(self, **tensors: th.Tensor | None) -> None:
        self.tensors = tensors

    def gather_plans(self, layer: _Affine) -> list[tuple[th.Tensor, th.Tensor]]:
        """The parts of the map in the network's one gather: indices into the flat coefficients and values each."""
        return []

    def assemble(
        self, layer: _Affine, parts: Sequence[th.Tensor], shared: Iterator[th.Tensor]
    ) -> tuple[th.Tensor, th.Tensor | None]:
        """
        The map's weight (rows, cols) and bias (rows,) or ``None``.

        :param layer: The map
        :param parts: Its weight and bias coefficients, flat (empty if no map reads its own)
        :param shared: The network's one gather, split into the parts of the maps that have ``gather_plans``, in order
        """
        raise NotImplementedError


class _View(_Assembly):
    """The coefficients are the weight and the bias, in order (the trivial group)."""

    name = "view"

    def assemble(
        self, layer: _Affine, parts: Sequence[th.Tensor], shared: Iterator[th.Tensor]
    ) -> tuple[th.Tensor, th.Tensor | None]:
        rows, cols = layer.shape
        weight, bias = parts
        return weight.view(rows, cols), bias if layer.n_bias_basis else None  # the bias part is (rows,) already


class _Shared(_Assembly):
    """
    The weight and the bias are parts of the network's one gather (``_gather_plan``).

    :param supports: The weight's basis, and the bias's if the map has a bias, as disjoint supports
    """

    name = "shared"

    def __init__(self, supports: list[SparseBasis]) -> None:
        super().__init__()
        self.supports = supports

    def gather_plans(self, layer: _Affine) -> list[tuple[th.Tensor, th.Tensor]]:
        """The weight's gather, and the bias's."""
        starts = (layer.weight_offset, layer.bias_offset)
        return [
            _gather_plan(support, layer.out_channels, channels, start)
            for support, channels, start in zip(self.supports, (layer.in_channels, 1), starts)
        ]

    def assemble(
        self, layer: _Affine, parts: Sequence[th.Tensor], shared: Iterator[th.Tensor]
    ) -> tuple[th.Tensor, th.Tensor | None]:
        rows, cols = layer.shape
        return next(shared).view(rows, cols), next(shared) if layer.n_bias_basis else None


def _gathered(coefficients: th.Tensor, index: th.Tensor, value: th.Tensor | None, rows: int, cols: int) -> th.Tensor:
    """A weight or bias from its coefficients (out, in, basis) by a gather of each output channel's rows."""
    o = coefficients.shape[0]
    assembled = th.index_select(coefficients.reshape(o, -1), 1, index)
    if value is not None:
        assembled = assembled.view(o, value.shape[0], -1, value.shape[2]).mul_(value)
    return assembled.view(rows, cols)


class _OwnGather(_Assembly):
    """
    A gather of the map's own, with an index the size of one output channel's rows (``_gather_index``).

    :param supports: The weight's basis, and the bias's if the map has a bias, as disjoint supports
    :param in_channels: The map's input channels
    """

    name = "own"

    def __init__(self, supports: list[SparseBasis], in_channels: int, **tensors: th.Tensor | None) -> None:
        weight, bias = supports[0], supports[1] if len(supports) > 1 else None
        super().__init__(
            weight_index=_gather_index(weight, in_channels),
            weight_value=_gather_value(weight),
            bias_index=None if bias is None else _gather_index(bias, 1),
            bias_value=None if bias is None else _gather_value(bias),
            **tensors,
        )

    def assemble(
        self, layer: _Affine, parts: Sequence[th.Tensor], shared: Iterator[th.Tensor]
    ) -> tuple[th.Tensor, th.Tensor | None]:
        rows, cols = layer.shape
        o, c_in = layer.out_channels, layer.in_channels
        t = self.tensors
        weight = _gathered(
            parts[0].view(o, c_in, layer.n_basis), cast(th.Tensor, t["weight_index"]), t["weight_value"], rows, cols
        )
        if not layer.n_bias_basis:
            return weight, None
        bias = parts[1].view(o, 1, layer.n_bias_basis)
        return weight, _gathered(bias, cast(th.Tensor, t["bias_index"]), t["bias_value"], rows, 1).view(rows)


class _Stacked(_OwnGather):
    """
    A gather of its own, and in a pass with gradients no weight at all: one product of the coefficients with a gather
    of the input (``_stack_plan``).

    :param supports: The weight's basis, and the bias's if the map has a bias, as disjoint supports
    :param in_channels: The map's input channels
    :param plan: The input gather's indices and values (``_stack_plan``)
    """

    def __init__(self, supports: list[SparseBasis], in_channels: int, plan: tuple[th.Tensor, th.Tensor | None]) -> None:
        super().__init__(supports, in_channels, stack_index=plan[0], stack_value=plan[1])

    def product(self, layer: _Affine, x: th.Tensor, weight: th.Tensor, bias: th.Tensor) -> th.Tensor:
        """The map of ``x`` (..., cols) from its flat weight and bias coefficients."""
        rows, cols = layer.shape
        d_out, o = layer.rep_out.dim, layer.out_channels
        lead = x.shape[:-1]
        x = x.reshape(-1, cols)
        n = x.shape[0]
        gathered = th.index_select(x, 1, cast(th.Tensor, self.tensors["stack_index"]))
        value = self.tensors["stack_value"]
        if value is not None:
            gathered = gathered.view(n, d_out, layer.in_channels, -1).mul_(value)
        y = F.linear(gathered.view(n * d_out, -1), weight.view(o, -1), bias if layer.n_bias_basis else None)
        return y.view(n, d_out, o).transpose(1, 2).reshape(*lead, rows)


class _DenseProduct(_Assembly):
    """
    One product of the coefficients with the dense basis (bases without disjoint supports). The coefficients come as
    they are through the network's one gather, which saves the network a split of its coefficients (and the
    backward pass a node) when every other map is shared.

    :param bases: The weight's basis, and the bias's if the map has a bias
    """

    name = "dense"

    def __init__(self, bases: tuple[SparseBasis | np.ndarray, ...]) -> None:
        flat = [th.tensor(_dense(basis), dtype=th.float32).flatten(1) for basis in bases]  # (K, d_out d_in) each
        super().__init__(weight_basis=flat[0], bias_basis=flat[1] if len(flat) > 1 else None)

    def gather_plans(self, layer: _Affine) -> list[tuple[th.Tensor, th.Tensor]]:
        """The weight's coefficients (none for a map with no equivariant weight) and the bias's, each as a run."""
        runs = [(layer.weight_offset, layer.out_channels * layer.in_channels * layer.n_basis)]
        if layer.n_bias_basis:
            runs.append((layer.bias_offset, layer.out_channels * layer.n_bias_basis))
        return [(th.arange(start, start + size), th.ones(size)) for start, size in runs]

    def assemble(
        self, layer: _Affine, parts: Sequence[th.Tensor], shared: Iterator[th.Tensor]
    ) -> tuple[th.Tensor, th.Tensor | None]:
        # the products of _combine, with as few views as the layout allows: each is a node of the backward pass
        rows, cols = layer.shape
        o, c_in = layer.out_channels, layer.in_channels
        weight = th.mm(next(shared).view(o * c_in, layer.n_basis), cast(th.Tensor, self.tensors["weight_basis"]))
        if c_in == 1:  # (o, a b) is already the weight's row-major layout
            weight = weight.view(rows, cols)
        else:
            weight = weight.view(o, c_in, layer.rep_out.dim, layer.rep_in.dim).transpose(1, 2).reshape(rows, cols)
        if not layer.n_bias_basis:
            return weight, None
        bias = th.mm(next(shared).view(o, layer.n_bias_basis), cast(th.Tensor, self.tensors["bias_basis"]))
        return weight, bias.view(rows)


def _choose_assembly(bases: tuple[SparseBasis | np.ndarray, ...], entries: int, in_channels: int) -> _Assembly:
    """
    How a map whose weight (and bias) have these bases is assembled: views of the coefficients (the trivial group),
    the network's one gather or one of its own (bases with disjoint supports, below or from ``LARGE_WEIGHT`` weight
    entries; stacked where its output allows, ``_stack_plan``) or a product with the dense basis.

    :param bases: The weight's basis, and the bias's if the map has a bias
    :param entries: Entries of the map's weight
    :param in_channels: The map's input channels
    """
    sparse = [basis for basis in bases if isinstance(basis, SparseBasis) and basis.size]
    if len(sparse) < len(bases):
        return _DenseProduct(bases)
    if all((basis.value == 1).all() and basis.value.size == 1 for basis in sparse):
        return _View()
    if entries < LARGE_WEIGHT:
        return _Shared(sparse)
    plan = _stack_plan(sparse[0], in_channels)
    plain_bias = len(sparse) == 1 or (sparse[1].size == 1 and bool((sparse[1].value == 1).all()))
    return _Stacked(sparse, in_channels, plan) if plan is not None and plain_bias else _OwnGather(sparse, in_channels)


def _plan_layer(
    spec: AffineSpec, offset: int
) -> tuple[_Affine, _Assembly, tuple[SparseBasis | np.ndarray, SparseBasis | np.ndarray | None]]:
    """
    One map whose coefficients start at ``offset``: where they sit, how it is assembled, and its weight and bias bases.

    :param spec: The map
    :param offset: Its first coefficient in the flat vector
    """
    r_in, r_out, c_in, c_out = spec.rep_in, spec.rep_out, spec.in_channels, spec.out_channels
    if r_in.order == 1:  # the trivial group: one channel per feature lays the coefficients out as the weights
        r_in, r_out, c_in, c_out = r_in.trivial(), r_out.trivial(), c_in * r_in.dim, c_out * r_out.dim
    weight_basis = _layer_basis(r_in, r_out)
    bias_basis = _layer_basis(r_out.trivial(), r_out) if spec.bias else None
    n_basis, n_bias = _size(weight_basis), _size(bias_basis)
    bases = (weight_basis, bias_basis) if n_bias and bias_basis is not None else (weight_basis,)
    assembly = _choose_assembly(bases, c_out * r_out.dim * c_in * r_in.dim, c_in)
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
        assembly=assembly.name,
        stacked=isinstance(assembly, _Stacked),
    )
    return layer, assembly, (weight_basis, bias_basis)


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

    Without gradients the assembled weights are cached, together with the coefficients' version and generation
    (``Coefficients``): every call compares those numbers, so any write (an optimiser step, ``load_state_dict``,
    SB3's ``load_from_vector``, ``vector_to_parameters``, ``.data`` writes, a replaced ``.data``) is seen, at no cost
    that grows with the network, and the weights are assembled again. A coefficient parameter that is not
    ``Coefficients`` (one set by hand, or ``load_state_dict(assign=True)``) is never cached. Modules whose coefficients
    change before every call (target networks under ``polyak_update``) gain nothing from the cache: pass
    ``cache_weight=False`` (or call ``set_weight_cache``), as after a write through a NumPy view of the coefficients.
    The cache is not part of the ``state_dict``.

    :param specs: The maps
    :param cache_weight: Whether gradient-free calls may reuse the assembled weights
    """

    shared_index: th.Tensor | None
    shared_values: th.Tensor | None

    def __init__(self, specs: list[AffineSpec], cache_weight: bool = True) -> None:
        super().__init__()
        self.cache_weight = cache_weight
        # the coefficients' state the weights were assembled at, the parameter itself (one set in its place is another
        # object) and the assembled weights
        self._cache: tuple[tuple[int, int, int], th.Tensor, list[tuple[th.Tensor, th.Tensor | None]]] | None = None
        self._bases: list[tuple[SparseBasis | np.ndarray, SparseBasis | np.ndarray | None]] = []
        self._part_sizes: list[int] = []  # the weight and bias coefficients of each layer, in order
        layers: list[_Affine] = []
        assemblies: list[_Assembly] = []
        offset = 0
        for spec in specs:
            layer, assembly, bases = _plan_layer(spec, offset)
            offset = layer.bias_offset + layer.out_channels * layer.n_bias_basis
            self._part_sizes += [
                layer.out_channels * layer.in_channels * layer.n_basis,
                layer.out_channels * layer.n_bias_basis,
            ]
            layers.append(layer)
            assemblies.append(assembly)
            self._bases.append(bases)
        self.layers = layers
        self.assemblies = assemblies
        for i, assembly in enumerate(assemblies):  # each map's tensors, as buffers of the network
            for name, tensor in assembly.tensors.items():
                self.register_buffer(f"layer{i}_{name}", tensor, persistent=False)
        self.coefficients = Coefficients(th.empty(offset))
        self._register_shared_gather(layers, assemblies)
        # some layer reads its own coefficient parts
        self._split = any(layer.assembly not in ("shared", "dense") for layer in layers)
        self.reset_parameters()

    def _register_shared_gather(self, layers: list[_Affine], assemblies: list[_Assembly]) -> None:
        """The network's one gather (``gather_plans``, in order): ``shared_index`` and ``shared_values``."""
        plans = [plan for layer, assembly in zip(layers, assemblies) for plan in assembly.gather_plans(layer)]
        self._shared_sizes = [len(index) for index, _ in plans]
        values = th.cat([v for _, v in plans]) if plans else th.ones(0)
        self.register_buffer("shared_index", th.cat([index for index, _ in plans]) if plans else None, persistent=False)
        self.register_buffer("shared_values", None if bool((values == 1).all()) else values, persistent=False)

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
                variance = self._init_variance(layer)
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

    def _init_variance(self, layer: AffineSpec) -> float:
        """The variance ``reset_parameters`` gives a map's assembled weight entries (see there)."""
        fan_out, fan_in = layer.shape
        return 1.0 / (3.0 * fan_in) if layer.gain is None else layer.gain**2 / max(fan_in, fan_out)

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
        shared: Iterator[th.Tensor] = iter(())
        if self.shared_index is not None:
            values = th.index_select(self.coefficients, 0, self.shared_index)  # faster than take, both ways
            if self.shared_values is not None:
                values = values.mul_(self.shared_values)  # in place: the gather's backward does not read its output
            shared = iter(values.split_with_sizes(self._shared_sizes))
        parts: tuple[th.Tensor, ...] = ()
        if self._split:
            parts = self.coefficients.split_with_sizes(self._part_sizes)
        out: list[tuple[th.Tensor, th.Tensor | None] | None] = []
        for i, (layer, assembly) in enumerate(zip(self.layers, self.assemblies)):
            if skip_stacked and layer.stacked:
                out.append(None)
            else:
                out.append(assembly.assemble(layer, parts[2 * i : 2 * i + 2], shared))
        return out, parts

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

    def apply_maps(
        self, x: th.Tensor, activation: nn.Module | None = None, n_activations: int = 0, before: Sequence[nn.Module] = ()
    ) -> th.Tensor:
        """
        The maps one after the other, the first ``n_activations`` followed by ``activation``: with the cached weights
        when no gradient is needed, otherwise with the weights assembled now and stacked layers as one product with
        their gathered input (no weight assembled: their backward pass is two products, as a plain layer's).

        :param x: Input features (..., in_features)
        :param activation: Point-wise activation
        :param n_activations: How many maps, from the first, are followed by the activation
        :param before: Modules applied to the input of the first maps, one each (a normalisation)
        """
        weights: Sequence[tuple[th.Tensor, th.Tensor | None] | None]
        parts: tuple[th.Tensor, ...]
        if self._caching():
            weights, parts = self._cached(), ()
        else:
            if self._cache is not None:  # a module's __setattr__ costs more than the test
                self._cache = None
            weights, parts = self._assemble(skip_stacked=True)
        for i, weight_and_bias in enumerate(weights):
            if i < len(before):
                x = before[i](x)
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
        return cast(_Stacked, self.assemblies[i]).product(self.layers[i], x, weight, bias)

    def _caching(self) -> bool:
        """Whether this call may use the cached weights: the cache is on and no gradient of the coefficients is needed."""
        return may_reuse(self.cache_weight, self.coefficients)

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
        state = write_state(coefficients)
        if cache is None or cache[0] != state or cache[1] is not coefficients:
            with th.no_grad():
                cache = self._cache = (state, coefficients, self.assemble())
        return cache[2]

    def _apply(self, fn, recurse=True):  # .to(), .double(), ...: new tensors, so the cache goes
        self._cache = None
        out = super()._apply(fn, recurse)
        for i, assembly in enumerate(self.assemblies):  # the assemblies read the converted buffers
            assembly.tensors = {name: self._buffers[f"layer{i}_{name}"] for name in assembly.tensors}
        return out

    def extra_repr(self) -> str:
        layers = ", ".join(
            f"{a.in_channels}x{a.rep_in.name}({a.rep_in.dim})->{a.out_channels}x{a.rep_out.name}({a.rep_out.dim}) {a.assembly}"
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
        if hasattr(network, "cache_weight"):  # EquivariantMaps, and the convolutions of nn.conv
            caching: Any = network
            caching.cache_weight, caching._cache = enabled, None

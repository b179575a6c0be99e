"""
Equivariant convolutions of images: ``EquivariantConv2d`` (each kernel tied to its transformed copies, one ``conv2d``
a pass) and ``EquivariantCNN``, a stack of them from image channels to regular-representation features.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np
import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_equivariant.groups import Representation
from sb3_equivariant.groups.image import grid_source
from sb3_equivariant.nn.affine import Coefficients, may_reuse, write_state
from sb3_equivariant.nn.mlp import hidden_channels


def _sizes(value: int | Sequence[int]) -> tuple[int, int]:
    return (value, value) if isinstance(value, int) else (int(value[0]), int(value[1]))


class EquivariantConv2d(nn.Conv2d):
    """
    A 2-d convolution equivariant to a group acting on the pixel grid and the input channels, into channels of the
    regular representation: output channel ``j * |G| + h`` correlates the input with free kernel ``j`` moved by
    element ``h`` (its taps moved on the grid, its input channels permuted and signed as the input's), so that moving
    the input by ``g`` moves each output channel's slots by ``g`` and its map on the grid. The tied kernel is gathered
    from the free one once a pass, and one ``conv2d`` runs; with the trivial group it is a plain ``Conv2d``.

    The module is an ``nn.Conv2d`` whose ``weight`` and ``bias`` are the free ones, ``(out / |G|, in, kh, kw)`` and
    ``(out / |G|,)``: initialisations written for ``nn.Conv2d`` (PyTorch's default, SB3's orthogonal ``init_weights``)
    initialise them, and every entry of the tied kernel is one free entry, as in a plain convolution. The sampled
    positions of the output must be symmetric on the grid: ``(size + 2 padding - kernel) % stride == 0`` along every
    axis the group moves (``output_shape``).

    :param grid: The group's 2 x 2 grid matrices, (n, 2, 2), in its element order
    :param rep_in: How the group acts on the input channels: signed permutations (image channels, or regular copies)
    :param out_features: Output channels, a multiple of the group order (``out_features / |G|`` regular copies)
    :param kernel_size: Kernel size (square if an element swaps the grid's axes)
    :param stride: Stride
    :param padding: Zero padding
    :param bias: Whether to add an invariant bias (one per regular copy)
    """

    index: th.Tensor
    values: th.Tensor | None

    def __init__(
        self,
        grid: np.ndarray,
        rep_in: Representation,
        out_features: int,
        kernel_size: int | Sequence[int],
        stride: int | Sequence[int] = 1,
        padding: int | Sequence[int] = 0,
        bias: bool = True,
    ) -> None:
        permutations = rep_in.signed_permutations()
        if permutations is None:
            raise ValueError(
                f"an equivariant convolution needs input channels moved by signed permutations, not '{rep_in.name}'"
            )
        order, copies = rep_in.order, hidden_channels(out_features, rep_in.order)
        super().__init__(rep_in.dim, copies, _sizes(kernel_size), _sizes(stride), _sizes(padding), bias=bias)
        self.order, self.copies, self.out_features = order, copies, out_features
        self.grid = np.asarray(grid)
        kh, kw = self.kernel_size
        source, sign = permutations
        taps = np.stack([grid_source(m, (kh, kw)) for m in self.grid])  # (n, kh * kw)
        # tied[j, h, c, t] = sign[h, c] * free[j, source[h, c], taps[h, t]]
        index = source[:, :, None] * (kh * kw) + taps[:, None, :]
        values = np.broadcast_to(sign[:, :, None], index.shape)
        signed = bool((values != 1).any())
        self.tied = not (order == 1 and (index.reshape(-1) == np.arange(index.size)).all() and not signed)
        self.register_buffer("index", th.as_tensor(index.reshape(-1), dtype=th.long), persistent=False)
        # the signs of the tied entries, kept only where some are negative
        signs = th.tensor(values.reshape(-1), dtype=th.float32) if signed else None
        self.register_buffer("values", signs, persistent=False)
        # every write of the free kernel and bias is seen (see Coefficients), so gradient-free calls may reuse the tied ones
        self.weight = Coefficients(self.weight.data)
        if self.bias is not None:
            self.bias = Coefficients(self.bias.data)
        self.cache_weight = True
        self._cache: tuple[tuple, th.Tensor, th.Tensor | None, th.Tensor, th.Tensor | None] | None = None

    @property
    def moved_axes(self) -> tuple[bool, bool]:
        """Whether some element moves grid axis 0 and axis 1 (flips or swaps them)."""
        return _moved_axes(self.grid)

    def full_weight(self) -> th.Tensor:
        """The tied kernel, (out_features, in_channels, kh, kw) (see ``tied_parameters``)."""
        return self.tied_parameters()[0]

    def tied_parameters(self) -> tuple[th.Tensor, th.Tensor | None]:
        """
        The tied kernel and bias (each free bias once per slot); for a call that needs no gradient of the free ones,
        those gathered last while the free ones have not changed since (``cache_weight``, as ``EquivariantMaps``).
        """
        weight, bias = self.weight, self.bias
        if not self.tied:
            return weight, bias
        if not may_reuse(self.cache_weight, weight, bias):
            self._cache = None
            return self._tied(), self._tied_bias()
        state, cache = tuple(write_state(p) for p in (weight, bias) if p is not None), self._cache
        if cache is None or cache[0] != state or cache[1] is not weight or cache[2] is not bias:
            with th.no_grad():
                cache = self._cache = (state, weight, bias, self._tied(), self._tied_bias())
        return cache[3], cache[4]

    def _tied_bias(self) -> th.Tensor | None:
        return None if self.bias is None else self.bias.repeat_interleave(self.order)

    def _tied(self) -> th.Tensor:
        """The tied kernel, gathered from the free one now."""
        kh, kw = self.kernel_size
        # index_select (whose backward is an index_add) costs a third of an indexing's gather and scatter
        tied = th.index_select(self.weight.reshape(self.copies, -1), 1, self.index)
        if self.values is not None:
            tied = tied * self.values
        return tied.view(self.out_features, self.in_channels, kh, kw)

    def _apply(self, fn, recurse=True):  # .to(), .double(), ...: new tensors, so the cache goes
        self._cache = None
        return super()._apply(fn, recurse)

    def extra_repr(self) -> str:
        regular = f"{self.copies} regular channels of {self.order}" if self.tied else "plain"
        return f"{self.in_channels}, {self.out_features} ({regular}), kernel_size={self.kernel_size}, stride={self.stride}" + (
            f", padding={self.padding}" if any(self.padding) else ""
        )

    def forward(self, x: th.Tensor) -> th.Tensor:
        weight, bias = self.tied_parameters()
        if x.shape[-2:] == weight.shape[-2:] and not any(self.padding):
            # a window over the whole map is Flatten and Linear, which runs 1.2-3x faster than conv2d on a CPU
            return F.linear(x.flatten(-3), weight.flatten(1), bias)[..., None, None]
        return F.conv2d(x, weight, bias, self.stride, self.padding)

    def output_shape(self, shape: tuple[int, int]) -> tuple[int, int]:
        """
        The output map's size for an input map of ``shape``; ``ValueError`` unless the sampled positions are symmetric
        along every axis the group moves.

        :param shape: Input (rows, columns)
        """
        kernel, stride, padding = cast(tuple[int, int], self.kernel_size), cast(tuple[int, int], self.stride), self.padding
        return check_grid(shape, kernel, stride, cast(tuple[int, int], padding), self.moved_axes, "convolution")


def _moved_axes(grid: np.ndarray) -> tuple[bool, bool]:
    return bool((grid[:, 0, 0] != 1).any()), bool((grid[:, 1, 1] != 1).any())


def check_grid(
    shape: tuple[int, int],
    kernel: tuple[int, int],
    stride: tuple[int, int],
    padding: tuple[int, int],
    moved: tuple[bool, bool],
    what: str,
) -> tuple[int, int]:
    """
    The output size of a sliding window (convolution or pooling) over a map of ``shape``; ``ValueError`` naming the
    fix unless it fits the map and, along each ``moved`` axis, its positions are symmetric (the last window ends where
    the map ends: ``(size + 2 padding - kernel) % stride == 0``), which a group moving that axis needs.

    :param shape: Input (rows, columns)
    :param kernel: Window size
    :param stride: Stride
    :param padding: Zero padding
    :param moved: Whether the group moves each axis
    :param what: The layer, for messages
    """
    out = []
    for axis, (size, k, s, p, m) in enumerate(zip(shape, kernel, stride, padding, moved)):
        span = size + 2 * p - k
        if span < 0:
            raise ValueError(f"a {what} with kernel {k} does not fit a {size}-wide map (axis {axis}): use a smaller kernel")
        if m and span % s:
            raise ValueError(
                f"a {what} with kernel {k}, stride {s} and padding {p} over a {size}-wide map (axis {axis}) leaves "
                f"{span % s} pixel(s) unread at one side, so it is not symmetric under the group's flips: choose sizes "
                "with (size + 2 padding - kernel) divisible by the stride"
            )
        out.append(span // s + 1)
    return out[0], out[1]


@dataclass(frozen=True)
class Conv:
    """
    A convolution of ``EquivariantCNN``, followed by its activation.

    :param channels: Output channels (a multiple of the group order)
    :param kernel: Kernel size
    :param stride: Stride
    :param padding: Zero padding
    """

    channels: int
    kernel: int
    stride: int = 1
    padding: int = 0


@dataclass(frozen=True)
class MaxPool:
    """
    A max pooling of ``EquivariantCNN`` (it commutes with any permutation of channels and, on a symmetric grid, of
    pixels).

    :param kernel: Window size
    :param stride: Stride (default: the window size)
    """

    kernel: int
    stride: int | None = None


class EquivariantCNN(nn.Module):
    """
    Convolutions, activations and poolings from an image to a vector of ``features_dim`` regular-representation
    features: as a plain CNN with ``Flatten`` and ``Linear`` after its last layer, except that the flatten-and-linear
    is a convolution whose kernel covers the whole last map (one output position), so its output is equivariant too.
    With the trivial group it is that plain CNN.

    :param grid: The group's 2 x 2 grid matrices, (n, 2, 2)
    :param rep_in: How the group acts on the image channels (signed permutations)
    :param image_shape: The input's (channels, rows, columns), as the network receives it (channels first)
    :param layers: ``Conv`` and ``MaxPool`` layers in order
    :param features_dim: Output features (a multiple of the group order)
    :param activation_fn: Point-wise activation class (after every convolution and the output)
    """

    def __init__(
        self,
        grid: np.ndarray,
        rep_in: Representation,
        image_shape: tuple[int, int, int],
        layers: Sequence[Conv | MaxPool],
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
    ) -> None:
        super().__init__()
        channels, rows, cols = image_shape
        if channels != rep_in.dim:
            raise ValueError(f"the image has {channels} channels, but the group acts on {rep_in.dim}")
        modules: list[nn.Module] = []
        rep, shape = rep_in, (rows, cols)
        for layer in layers:
            if isinstance(layer, MaxPool):
                stride = layer.stride or layer.kernel
                shape = check_grid(shape, (layer.kernel,) * 2, (stride,) * 2, (0, 0), _moved_axes(grid), "max pooling")
                modules.append(nn.MaxPool2d(layer.kernel, stride))
                continue
            conv = EquivariantConv2d(grid, rep, layer.channels, layer.kernel, layer.stride, layer.padding)
            shape = conv.output_shape(shape)
            modules += [conv, activation_fn()]
            rep = rep.regular().copies(conv.copies)
        self.convolutions = nn.Sequential(*modules)
        self.output = EquivariantConv2d(grid, rep, features_dim, shape)
        self.activation = activation_fn()
        self.features_dim = features_dim

    def forward(self, images: th.Tensor) -> th.Tensor:
        return self.activation(self.output(self.convolutions(images)).flatten(1))

"""
Canonical frames: exact equivariance to the continuous rotations SO(2) by turning every rotating pair of the input
into the frame of one of them, running a network there, and turning rotating outputs back.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch as th
from torch import nn

Pair = tuple[int, int]


def _turn_matrix(size: int, pairs: Sequence[Pair], direction: float) -> th.Tensor:
    """
    ``[P0 | Pc | Ps]`` (size, 3 size) with ``v P0`` the entries outside the pairs, ``v Pc`` those in them and ``v Ps``
    each pair ``(x, y)`` as ``direction * (-y, x)``: turning by an angle is ``v P0 + cos (v Pc) + sin (v Ps)``
    (``direction`` -1 turns by minus the angle). Entries are 0 and +-1, so the products are exact.
    """
    keep, same, swap = th.eye(size), th.zeros(size, size), th.zeros(size, size)
    for x, y in pairs:
        keep[x, x] = keep[y, y] = 0.0
        same[x, x] = same[y, y] = 1.0
        swap[y, x], swap[x, y] = -direction, direction
    return th.cat([keep, same, swap], dim=1)


def _check_pairs(pairs: Sequence[Pair], size: int) -> list[Pair]:
    out = [(int(x), int(y)) for x, y in pairs]
    if any(not (0 <= i < size) for pair in out for i in pair):
        raise ValueError(f"pairs {out} index past the {size} entries they turn")
    return out


class PairTurn(nn.Module):
    """
    Turns given ``(x, y)`` pairs of a vector counter-clockwise by an angle given as ``(cos, sin)`` (clockwise with
    ``inverse``) and keeps its other entries: one product with a fixed matrix of 0 and +-1 and two multiply-adds.

    :param pairs: The pairs
    :param size: Size of the vectors
    :param inverse: Whether to turn by minus the angle (into the frame whose angle it is)
    """

    matrix: th.Tensor

    def __init__(self, pairs: Sequence[Pair], size: int, inverse: bool = False) -> None:
        super().__init__()
        self.pairs, self.size, self.inverse = _check_pairs(pairs, size), size, inverse
        self.register_buffer("matrix", _turn_matrix(size, self.pairs, -1.0 if inverse else 1.0), persistent=False)

    def forward(self, v: th.Tensor, cos: th.Tensor, sin: th.Tensor) -> th.Tensor:
        """
        :param v: Vectors (..., size)
        :param cos: (..., 1)
        :param sin: (..., 1)
        """
        if not self.pairs:
            return v
        keep, same, swap = (v @ self.matrix).split_with_sizes([self.size] * 3, dim=-1)
        return th.addcmul(th.addcmul(keep, cos, same), sin, swap)

    def extra_repr(self) -> str:
        return f"pairs={self.pairs}" + (", inverse=True" if self.inverse else "")


class CanonicalFrame(nn.Module):
    """
    The frame of an input: the angle ``phi`` of its ``frame`` pair. ``forward`` turns every rotating pair by ``-phi``
    (the frame pair becomes ``(r, 0)``), so that every rotated copy of an input has the same canonical input, and gives
    ``(cos phi, sin phi)`` with it, to turn outputs back. Where the frame pair is zero there is no frame: ``(cos phi,
    sin phi)`` is ``(0, 0)``, which zeroes every rotating pair of the canonical input and every output turned back (so
    the result is still exactly equivariant there, and sees only the invariant entries); frame pairs shorter than
    ``EPSILON`` give a proportionally shorter ``(cos phi, sin phi)``, on the way to zero.

    With ``recall`` above 0, in training mode, the frame remembers the results for its ``recall`` latest inputs that
    no gradient flows to, and gives them again for an input with the same bits (compared, so also a write that torch
    does not see, into a NumPy view, is seen). Off-policy training reads each batch of observations several times (the
    actor, the critic twice), so one frame shared by a policy's networks (``share_frames``) works each out once; acting
    (SB3 puts the policy in eval mode) reads each observation once, and the frame keeps nothing.

    :param frame: The pair that defines the frame
    :param pairs: Every rotating pair of the input (the frame's included)
    :param size: Size of the input
    :param recall: How many latest inputs' results are kept
    """

    #: Smallest frame length divided by: a shorter frame pair gives ``(cos, sin)`` of length ``|frame| / EPSILON``
    #: (a scaled rotation: still exact, and (0, 0) at zero, not 0 / 0). The squares of shorter float32 pairs underflow.
    EPSILON = 1e-18

    matrix: th.Tensor

    def __init__(self, frame: Pair, pairs: Sequence[Pair], size: int, recall: int = 0) -> None:
        super().__init__()
        self.recall = recall
        self._recent: list[tuple[th.Tensor, th.dtype, tuple[th.Tensor, th.Tensor, th.Tensor]]] = []  # latest first
        self.frame = (int(frame[0]), int(frame[1]))
        self.pairs, self.size = _check_pairs(pairs, size), size
        if self.frame not in self.pairs:
            raise ValueError(f"the frame {self.frame} is not one of the turned pairs {self.pairs}")
        picks = th.zeros(size, 2)
        picks[self.frame[0], 0] = picks[self.frame[1], 1] = 1.0
        # one product gives the entries outside the pairs, those in them, their turned copies and the frame pair
        self.register_buffer("matrix", th.cat([_turn_matrix(size, self.pairs, -1.0), picks], dim=1), persistent=False)

    def forward(self, x: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """
        :param x: Inputs (..., size)
        :return: The canonical inputs (..., size), ``cos phi`` and ``sin phi`` (..., 1)
        """
        if not self._recalls(x):
            return self._canonical(x)
        bits = x.view(th.uint8)
        for seen, dtype, results in self._recent:
            if seen.shape == bits.shape and dtype == x.dtype and seen.device == bits.device and th.equal(seen, bits):
                return results
        results = self._canonical(x)
        self._recent.insert(0, (bits.clone(), x.dtype, results))
        del self._recent[self.recall :]
        return results

    def _recalls(self, x: th.Tensor) -> bool:
        """
        Whether a call may serve kept results and keep its own: in training mode only, not when a gradient flows to
        the input, in inference mode (inference tensors cannot enter a later graph), nor while traced or compiled (an
        exported network has no memory).
        """
        if not (self.recall and self.training) or (x.requires_grad and th.is_grad_enabled()) or not x.is_contiguous():
            return False
        return not (th.is_inference_mode_enabled() or th.jit.is_tracing() or th.compiler.is_compiling())

    def _canonical(self, x: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        keep, same, swap, frame = (x @ self.matrix).split_with_sizes([self.size, self.size, self.size, 2], dim=-1)
        direction = frame / th.linalg.vector_norm(frame, dim=-1, keepdim=True).clamp_min(self.EPSILON)
        cos, sin = direction.split_with_sizes([1, 1], dim=-1)
        return th.addcmul(th.addcmul(keep, cos, same), sin, swap), cos, sin

    def _apply(self, fn, recurse=True):  # .to(), .double(), ...: the results kept are of the old tensors
        self._recent.clear()
        return super()._apply(fn, recurse)

    def extra_repr(self) -> str:
        return f"frame={self.frame}, pairs={self.pairs}" + (f", recall={self.recall}" if self.recall else "")


def share_frames(module: nn.Module, recall: int = 2) -> None:
    """
    Give every network in a module that has a ``CanonicalFrame`` one frame for each kind of input (the same frame pair,
    pairs and size), which recalls its ``recall`` latest inputs' results (see ``CanonicalFrame``).

    :param module: A module holding networks with frames (a policy)
    :param recall: How many latest inputs' results the shared frames keep
    """
    shared: dict[tuple, CanonicalFrame] = {}
    for parent in list(module.modules()):
        for name, child in list(parent.named_children()):
            if isinstance(child, CanonicalFrame):
                key = (child.frame, tuple(child.pairs), child.size)
                frame = shared.setdefault(key, child)
                frame.recall = recall
                setattr(parent, name, frame)


class FramedNetwork(nn.Module):
    """
    A network made exactly equivariant to rotations by a canonical frame: the input (an observation, or an
    observation and an action for a critic) is put in the frame of its frame pair, the network runs, and the rotating
    pairs of its output are turned back. Invariant outputs (values, Q-values) have no output pairs.

    :param net: The network on canonical inputs (any module; a plain MLP for SO(2), a mirror-equivariant one for O(2))
    :param frame: The inputs' frame
    :param output_pairs: Rotating pairs of the output
    :param output_size: Size of the output (with ``output_pairs``)
    """

    def __init__(self, net: nn.Module, frame: CanonicalFrame, output_pairs: Sequence[Pair] = (), output_size: int = 0) -> None:
        super().__init__()
        self.net = net
        self.frame = frame
        self.turn = PairTurn(output_pairs, output_size)

    def forward(self, x: th.Tensor) -> th.Tensor:
        canonical, cos, sin = self.frame(x)
        return self.turn(self.net(canonical), cos, sin)


class FramedHead(nn.Module):
    """
    An output layer whose input ends with the frame's ``(cos phi, sin phi)`` (as ``FramedFeatures`` gives it): the
    layer runs on the rest, and the rotating pairs of its output are turned back by ``phi``.

    :param head: The layer on canonical features
    :param output_pairs: Rotating pairs of its output
    :param output_size: Size of its output
    """

    def __init__(self, head: nn.Module, output_pairs: Sequence[Pair], output_size: int) -> None:
        super().__init__()
        self.head = head
        self.turn = PairTurn(output_pairs, output_size)

    def forward(self, x: th.Tensor) -> th.Tensor:
        features, cos, sin = x.split_with_sizes([x.shape[-1] - 2, 1, 1], dim=-1)
        return self.turn(self.head(features), cos, sin)

"""
Skipped initialisations: networks that are built only to be replaced need not draw their random numbers, as long as
every later draw is the one it would have been. Inside ``skipped_draws()``, each float32 ``uniform_`` into a contiguous
CPU tensor from torch's default generator (what ``nn.Linear``'s default initialisation makes) leaves its tensor
unfilled and moves the generator on past the numbers it would have drawn (one 32-bit Mersenne Twister output per
float32 number). Every other operation runs as it is, and so does every draw while other Python threads run.
"""

from __future__ import annotations

import struct
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import torch as th
from torch import nn
from torch.utils._python_dispatch import TorchDispatchMode

#: The head of the CPU generator's state: initial seed, ``left``, ``seeded``, ``next``; the 624 words (each as uint64) follow
_HEAD = struct.Struct("<QiiQ")
_WORDS = 624
#: The state's size in the torch versions whose layout this reads (the rest: the cached normal samples)
_STATE_BYTES = 5056
_FLOAT32_MAX = float(th.finfo(th.float32).max)


def advance_generator(draws: int) -> None:
    """
    Move torch's default CPU generator on by ``draws`` outputs of its Mersenne Twister, as ``draws`` float32 uniform
    numbers would, without making them.

    :param draws: How many 32-bit outputs to skip
    """
    if draws == 0:
        return
    state = bytearray(th.get_rng_state().numpy().tobytes())
    seed, left, seeded, _ = _HEAD.unpack_from(state)
    key = np.frombuffer(state, dtype="<u8", count=_WORDS, offset=_HEAD.size).astype(np.uint32)
    twister = np.random.MT19937(0)  # its state is replaced below
    # torch reads word ``next`` and has ``left = 625 - next`` outputs before it twists; numpy's ``pos`` is that ``next``
    twister.state = {"bit_generator": "MT19937", "state": {"key": key, "pos": _WORDS + 1 - left}}
    twister.random_raw(draws, output=False)
    moved = twister.state["state"]
    position = int(moved["pos"])
    _HEAD.pack_into(state, 0, seed, _WORDS + 1 - position, seeded, position)
    state[_HEAD.size : _HEAD.size + 8 * _WORDS] = np.asarray(moved["key"], dtype="<u8").tobytes()
    th.set_rng_state(th.frombuffer(state, dtype=th.uint8).clone())


def _skippable(args: tuple, kwargs: dict) -> bool:
    """
    Whether an ``aten.uniform_`` call is one that is skipped: float32, on the CPU, from the default generator, into
    a contiguous tensor, over a range ``from <= to`` no wider than float32's largest number (any other call runs, and
    torch says what is wrong with it).
    """
    target: th.Tensor = args[0]
    low = args[1] if len(args) > 1 else kwargs.get("from", 0.0)
    high = args[2] if len(args) > 2 else kwargs.get("to", 1.0)
    return (
        kwargs.get("generator") is None
        and target.dtype == th.float32
        and target.device.type == "cpu"
        and target.is_contiguous()
        and low <= high
        and high - low <= _FLOAT32_MAX
    )


class _SkippedDraws(TorchDispatchMode):
    """Leaves the default generator's float32 ``uniform_`` draws on CPU tensors unmade and advances past them."""

    def __init__(self) -> None:
        super().__init__()
        self.unfilled: list[th.Tensor] = []
        # A generator state of another layout is left to draw, and so is every draw while other Python threads run:
        # moving the generator on is not atomic, and a number another thread drew meanwhile would be drawn again
        self.skips = th.get_rng_state().numel() == _STATE_BYTES and threading.active_count() == 1

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func is th.ops.aten.uniform_.default and self.skips and _skippable(args, kwargs):
            advance_generator(args[0].numel())
            self.unfilled.append(args[0])
            return args[0]
        return func(*args, **kwargs)


class SkippedDraws:
    """What ``skipped_draws`` left unfilled, to check that none of it is kept."""

    def __init__(self, unfilled: list[th.Tensor]) -> None:
        self._unfilled = unfilled

    def check_replaced(self, module: nn.Module) -> None:
        """
        Raise if a parameter or buffer of ``module`` shares memory with one of the unfilled tensors; then let them go.
        (A copy of one, or a tensor filled again inside the block, is not told apart: the block is for networks that
        are replaced as they are built.)

        :param module: The module whose networks replaced the ones built inside ``skipped_draws()``
        """
        unfilled = {tensor.untyped_storage().data_ptr() for tensor in self._unfilled if tensor.numel()}
        self._unfilled = []
        for name, tensor in [*module.named_parameters(), *module.named_buffers()]:
            if tensor.numel() and tensor.untyped_storage().data_ptr() in unfilled:
                raise RuntimeError(f"{type(module).__name__}.{name} was built with its initialisation skipped, and kept")


@contextmanager
def skipped_draws() -> Iterator[SkippedDraws]:
    """
    Build networks that are to be replaced without drawing their initial weights; call ``check_replaced`` on the
    finished module.
    """
    mode = _SkippedDraws()
    with mode:
        yield SkippedDraws(mode.unfilled)

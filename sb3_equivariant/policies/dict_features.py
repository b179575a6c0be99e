"""``KeyConcatExtractor``: the features of a ``Dict`` observation that a group acts on key by key."""

from __future__ import annotations

from collections.abc import Sequence

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor


class KeyConcatExtractor(BaseFeaturesExtractor):
    """
    The ``Box`` keys of a ``Dict`` observation concatenated in a group's key order (``KeyLayout``), each flattened and
    otherwise unchanged: the ``Dict`` counterpart of ``FlattenExtractor``. The group's observation matrices act on this
    vector, so the equivariant networks behind it are those of a flat observation. SB3's ``CombinedExtractor``
    concatenates the same keys in the space's order, which is the sorted order of a ``Dict`` built from a dict.

    :param observation_space: The ``Dict`` observation space
    :param keys: Its keys, in the group's order
    """

    def __init__(self, observation_space: spaces.Dict, keys: Sequence[str]) -> None:
        sizes = [int(spaces.flatdim(observation_space[key])) for key in keys]
        super().__init__(observation_space, features_dim=sum(sizes))
        self.keys = list(keys)

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        return th.cat([observations[key].flatten(1) for key in self.keys], dim=1)

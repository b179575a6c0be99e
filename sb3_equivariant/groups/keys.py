"""
``KeyLayout``: how a group acts on a ``Dict`` observation, key by key (numpy only). Each ``Box`` key has its own
matrices; the observation matrix of an element is their block-diagonal sum, in the layout's key order (sorted, as
gymnasium sorts the keys of a ``Dict`` built from a dict, and as SB3's ``CombinedExtractor`` then concatenates them).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from gymnasium import spaces

from sb3_equivariant.groups.representation import MATRIX_ATOL

#: Keys that must share one representation: HER writes achieved goals into ``desired_goal``
GOAL_KEYS = ("achieved_goal", "desired_goal")


class KeyLayout:
    """
    The keys of a ``Dict`` observation a group acts on, in concatenation order, with their sizes.

    :param keys: ``(key, size)`` pairs, in concatenation order
    """

    def __init__(self, keys: Sequence[tuple[str, int]]) -> None:
        self.keys = tuple((str(key), int(size)) for key, size in keys)
        names = [key for key, _ in self.keys]
        if not names or len(set(names)) != len(names) or any(size < 1 for _, size in self.keys):
            raise ValueError(f"a key layout needs distinct keys with positive sizes, got {list(self.keys)}")
        ends = np.cumsum([size for _, size in self.keys])
        self.slices = {key: slice(int(end - size), int(end)) for (key, size), end in zip(self.keys, ends)}

    @property
    def names(self) -> list[str]:
        """The keys, in concatenation order."""
        return [key for key, _ in self.keys]

    @property
    def dim(self) -> int:
        """The size of the concatenated observation."""
        return sum(size for _, size in self.keys)

    @classmethod
    def assemble(cls, per_key: Mapping[str, Sequence[np.ndarray] | np.ndarray], what: str) -> tuple[KeyLayout, list]:
        """
        The layout of matrices given key by key (sorted keys), and the block-diagonal matrix of each element.

        :param per_key: For each key, one square matrix per element (or generator)
        :param what: What the matrices are, for messages
        """
        keys = sorted(per_key)
        stacks = {key: np.asarray(per_key[key], dtype=np.float64) for key in keys}
        for key, stack in stacks.items():
            if stack.ndim != 3 or stack.shape[1] != stack.shape[2]:
                raise ValueError(f"{what} of key '{key}': expected one square matrix per element, got shape {stack.shape}")
        counts = {key: len(stack) for key, stack in stacks.items()}
        if len(set(counts.values())) != 1:
            raise ValueError(f"{what}: differing element counts per key {counts}; give one matrix per element for every key")
        layout = cls([(key, stacks[key].shape[1]) for key in keys])
        blocks = []
        for g in range(len(stacks[keys[0]])):
            matrix = np.zeros((layout.dim, layout.dim))
            for key in keys:
                matrix[layout.slices[key], layout.slices[key]] = stacks[key][g]
            blocks.append(matrix)
        return layout, blocks

    def validate(self, matrices: np.ndarray, name: str) -> None:
        """
        ``ValueError`` unless the observation matrices act on each key alone (block-diagonal in the layout) and the goal
        keys (``GOAL_KEYS``), if present, share one representation.

        :param matrices: Observation matrices, (order, dim, dim)
        :param name: The group's name, for messages
        """
        if matrices.shape[1] != self.dim:
            raise ValueError(f"group '{name}': its keys {list(self.keys)} add up to {self.dim}, not {matrices.shape[1]}")
        for key, block in self.slices.items():
            outside = np.delete(matrices[:, block, :], np.arange(self.dim)[block], axis=2)
            if np.abs(outside).max(initial=0.0) > MATRIX_ATOL:
                raise ValueError(f"group '{name}': its observation matrices mix key '{key}' with other keys; act key by key")
        goals = [key for key in GOAL_KEYS if key in self.slices]
        if len(goals) == 2:
            first, second = (matrices[:, self.slices[key], self.slices[key]] for key in goals)
            differs = first.shape != second.shape or not np.allclose(first, second, atol=MATRIX_ATOL)
            if differs:
                raise ValueError(
                    f"group '{name}': keys '{goals[0]}' and '{goals[1]}' must share one representation (HER writes "
                    "achieved goals into desired_goal), but the group acts on them differently; give both the same matrices"
                )

    def check_space(self, observation_space: spaces.Space, name: str) -> None:
        """
        ``ValueError`` unless the space is a ``Dict`` with exactly these keys, each a flat ``Box`` of its size.

        :param observation_space: The observation space
        :param name: The group's name, for messages
        """
        if not isinstance(observation_space, spaces.Dict):
            raise ValueError(
                f"group '{name}' acts on Dict observations with keys {', '.join(self.names)}, but the observation space is "
                f"{observation_space}: use a group of the flat vector, or the env's Dict observations"
            )
        given = list(observation_space.spaces)
        missing, extra = [k for k in self.names if k not in given], [k for k in given if k not in self.slices]
        if missing or extra:
            parts = ([f"no key {', '.join(missing)} in the space"] if missing else []) + (
                [f"nothing for key {', '.join(extra)}"] if extra else []
            )
            raise ValueError(
                f"group '{name}' does not match the Dict observation space (keys {', '.join(given)}): " + "; ".join(parts)
            )
        for key, size in self.keys:
            subspace = observation_space[key]
            if not isinstance(subspace, spaces.Box) or len(subspace.shape) != 1:
                raise ValueError(
                    f"group '{name}': key '{key}' is {subspace}, and a group acts on flat Box keys only; flatten it or "
                    "leave it out of the observation"
                )
            if subspace.shape[0] != size:
                raise ValueError(
                    f"group '{name}' acts on {size} entries of key '{key}', but the space has {subspace.shape[0]}"
                )

    def flatten(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """
        A ``Dict`` observation (a batch of them), as one array in the layout's order, shape (n, dim).

        :param obs: Arrays by key, each (n, size) or (size,)
        """
        missing = [key for key in self.names if key not in obs]
        if missing:
            raise ValueError(f"the observation has no key {', '.join(missing)}; it has {', '.join(obs)}")
        return np.concatenate([np.asarray(obs[key]).reshape(-1, size) for key, size in self.keys], axis=1)

    def unflatten(self, flat: np.ndarray) -> dict[str, np.ndarray]:
        """
        An array in the layout's order, shape (..., dim), as arrays by key, each (..., size).

        :param flat: The concatenated observations
        """
        return {key: flat[..., block] for key, block in self.slices.items()}

    def to_record(self) -> list[list]:
        """The layout as JSON-friendly data."""
        return [[key, size] for key, size in self.keys]

"""
``Symmetry``: what every symmetry group of an environment offers, finite (``GroupSpec``) or continuous
(``RotationSpec``), and ``GroupRecord``, the JSON data that model files keep of one (numpy only).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import TYPE_CHECKING, Literal, TypedDict

import numpy as np
from gymnasium import spaces

if TYPE_CHECKING:
    from sb3_equivariant.groups.keys import KeyLayout
    from sb3_equivariant.groups.spec import GroupSpec

ActionType = Literal["box", "discrete"]
Pair = tuple[int, int]


class GroupRecord(TypedDict, total=False):
    """
    What a model file keeps of its group (``Symmetry.to_record``): the name it was found by, its action type and its
    matrices (a finite group: ``obs``, ``action``, optionally ``rotation_generator``, and ``obs_keys`` for ``Dict``
    observations; an image group, ``kind`` ``"image"``: ``grid``, ``channels``, ``action``), or its rotating pairs
    (a rotation group, ``kind`` ``"rotation"``).
    """

    name: str
    action_type: ActionType
    kind: Literal["rotation", "image"]
    obs: list
    action: list
    rotation_generator: list
    obs_dim: int
    action_dim: int
    frame: list[int]
    obs_angles: list[list[int]]
    obs_vectors: list[list[int]]
    action_vectors: list[list[int]]
    reflection_obs: list
    reflection_action: list
    obs_keys: list[list]
    grid: list
    channels: list


class Symmetry(ABC):
    """
    A symmetry group acting on an environment's observations and actions (and, for ``check_symmetry``, on its
    simulator states). A network is built from two things it offers: ``network_group``, the finite group whose
    representations its layers commute with, and ``frame``, the observation pair a canonical frame turns to a fixed
    direction before the network runs (``None``: no frame, the group is finite).
    """

    name: str
    action_type: ActionType
    #: The observation pair whose angle defines the canonical frame (rotation groups); ``None`` for a finite group
    frame: Pair | None = None
    #: The observation pairs the canonical frame turns (rotation groups)
    obs_pairs: Sequence[Pair] = ()
    #: The action pairs the canonical frame turns back (rotation groups)
    action_pairs: Sequence[Pair] = ()
    #: How ``check_symmetry`` reads and sets the simulator state (``None``: the dynamics cannot be checked)
    simulator: str | None
    #: Simulator-state coordinates that are unbounded angles
    state_angles: tuple[int, ...]
    #: Why the dynamics cannot be checked, for a group without a simulator
    unchecked_reason: str | None
    #: How the group acts on a ``Dict`` observation, key by key (``None``: on a flat one)
    keys: KeyLayout | None = None

    @property
    @abstractmethod
    def obs_dim(self) -> int:
        """Observation dimension."""

    @property
    @abstractmethod
    def action_dim(self) -> int:
        """Action dimension (number of actions for ``Discrete``)."""

    @property
    @abstractmethod
    def network_group(self) -> GroupSpec:
        """The finite group a network's layers are equivariant to (a rotation group's on canonical observations)."""

    @abstractmethod
    def rotation(self, theta: float) -> np.ndarray:
        """The observation matrix of the rotation by ``theta`` (``ValueError`` for a group that does not rotate)."""

    @abstractmethod
    def check_spaces(self, observation_space: spaces.Space, action_space: spaces.Space) -> None:
        """``ValueError`` unless the group acts on these spaces."""

    @abstractmethod
    def to_record(self) -> GroupRecord:
        """What a model file keeps of the group."""

    @abstractmethod
    def same_matrices(self, other: object) -> bool:
        """Whether ``other`` is the same group acting in the same way."""


def record_matrix(value: list | None) -> np.ndarray | None:
    """A matrix a record keeps as nested lists, as an array (``None`` stays ``None``)."""
    return None if value is None else np.asarray(value, dtype=np.float64)


#: A group as a user or a file gives it: a registry name, a group, or a model file's record
GroupLike = str | Symmetry | GroupRecord

"""
``ImageGroupSpec``: a finite group acting on image observations through the pixel grid, the channels and the actions
(numpy only).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from gymnasium import spaces

from sb3_equivariant.groups.elements import as_matrices, closure, multiplication_table, validate_matrices
from sb3_equivariant.groups.representation import Representation, is_signed_permutation, regular_representation
from sb3_equivariant.groups.spec import GroupSpec
from sb3_equivariant.groups.symmetry import ActionType, GroupRecord, Symmetry

Layout = Literal["hwc", "chw"]
#: How ``check_symmetry`` can step mirrored copies of an image env's world (``None``: it cannot)
IMAGE_SIMULATORS: tuple[str | None, ...] = (None, "minigrid")


def grid_source(matrix: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """
    Where each cell of a transformed grid comes from: the flat indices ``source`` (row-major, into ``shape``) with
    ``(M x).flat[v] = x.flat[source[v]]``, for a 2 x 2 signed permutation ``M`` acting on cell positions about the grid's
    centre (``(M x)(M u) = x(u)``). A matrix that swaps the two axes needs a square grid.

    :param matrix: 2 x 2 signed permutation (an element of the square's symmetry group D4)
    :param shape: The grid's (rows, columns)
    """
    rows, cols = shape
    if matrix[0, 0] == 0 and rows != cols:
        raise ValueError(f"a quarter turn or a diagonal mirror of the pixel grid needs a square grid, not {rows} x {cols}")
    # doubled centred coordinates are integers for even and odd sizes alike
    r, c = np.meshgrid(2 * np.arange(rows) - (rows - 1), 2 * np.arange(cols) - (cols - 1), indexing="ij")
    inverse = np.rint(matrix.T).astype(np.int64)
    source = np.einsum("ij,jrc->irc", inverse, np.stack([r, c]))
    return (((source[0] + rows - 1) // 2) * cols + (source[1] + cols - 1) // 2).reshape(-1)


class ImageGroupSpec(Symmetry):
    """
    A finite symmetry group of an env with image observations: per element a transform of the pixel grid (a 2 x 2
    signed permutation of the two spatial axes, about the image's centre: flips, quarter turns, diagonal mirrors), a
    signed permutation of the channels and an action matrix.

    The grid's axes are the image's two spatial axes in the order the env produces them, whatever the channel axis:
    ``(rows, columns)`` for an (H, W, C) image, and the same for SB3's transposed (C, H, W) copy. Element ``g`` maps an
    image ``x`` to ``(g x)[c, M_g u] = sum_c' C_g[c, c'] x[c', u]``. Element 0 must be the identity, the elements
    closed under composition with one multiplication table for grid, channel and action matrices. Images of
    ``uint8`` pixels take channel permutations only (no signs).

    :param grid_matrices: One 2 x 2 signed permutation per element
    :param channel_matrices: One (C, C) signed permutation per element
    :param action_matrices: One (action_dim, action_dim) matrix per element (n x n permutations for ``Discrete(n)``)
    :param action_type: ``"box"`` or ``"discrete"``
    :param name: Name used in messages and the registry
    :param simulator: How ``check_symmetry`` steps mirrored copies of the env's world (``"minigrid"``), or ``None``
    :param unchecked_reason: Why the dynamics cannot be checked, for a group without a simulator, reported by
        ``check_symmetry``
    """

    state_angles = ()

    def __init__(
        self,
        grid_matrices: Sequence[np.ndarray] | np.ndarray,
        channel_matrices: Sequence[np.ndarray] | np.ndarray,
        action_matrices: Sequence[np.ndarray] | np.ndarray,
        action_type: ActionType = "discrete",
        name: str = "custom-image",
        *,
        simulator: str | None = None,
        unchecked_reason: str | None = None,
    ) -> None:
        if simulator not in IMAGE_SIMULATORS:
            raise ValueError(f"group '{name}': unknown simulator {simulator!r}; image groups know {IMAGE_SIMULATORS[1:]}")
        self.simulator = simulator
        self.name = name
        self.action_type: ActionType = action_type
        self.unchecked_reason = unchecked_reason
        stacks = {
            "grid": np.stack(as_matrices(grid_matrices, "grid")),
            "channel": np.stack(as_matrices(channel_matrices, "channel")),
            "action": np.stack(as_matrices(action_matrices, "action")),
        }
        counts = {what: len(stack) for what, stack in stacks.items()}
        if len(set(counts.values())) != 1:
            raise ValueError(f"group '{name}': differing element counts {counts}; give one matrix of each kind per element")
        if stacks["grid"].shape[1] != 2:
            raise ValueError(f"group '{name}': grid matrices act on the two spatial axes, so they are 2 x 2")
        for what in ("grid", "channel"):
            for g, m in enumerate(stacks[what]):
                if not is_signed_permutation(m):
                    raise ValueError(
                        f"group '{name}': {what} matrix of element {g} is not a signed permutation; an image group moves "
                        "pixels and channels, it does not mix them"
                    )
        validate_matrices(stacks, name, action_type)
        self.table = multiplication_table(stacks, name)
        self.grid = Representation(stacks["grid"], self.table, "grid")
        self.channels = Representation(stacks["channel"], self.table, "channels")
        self.action = Representation(stacks["action"], self.table, "action")
        self._network_group = GroupSpec(regular_representation(self.table).matrices, self.action.matrices, action_type, name)

    @classmethod
    def from_generators(
        cls,
        grid_generators: Sequence[np.ndarray],
        channel_generators: Sequence[np.ndarray],
        action_generators: Sequence[np.ndarray],
        action_type: ActionType = "discrete",
        name: str = "custom-image",
        *,
        max_order: int = 64,
        simulator: str | None = None,
        unchecked_reason: str | None = None,
    ) -> ImageGroupSpec:
        """
        Build a spec from generators: the identity first, then every product of generators.

        :param grid_generators: The 2 x 2 grid matrix of each generator
        :param channel_generators: The channel matrix of each generator
        :param action_generators: The action matrix of each generator
        :param action_type: ``"box"`` or ``"discrete"``
        :param name: Name of the group
        :param max_order: Largest group accepted
        :param simulator: See the class
        :param unchecked_reason: See the class
        """
        gens = [
            as_matrices(grid_generators, "grid generator"),
            as_matrices(channel_generators, "channel generator"),
            as_matrices(action_generators, "action generator"),
        ]
        if len({len(g) for g in gens}) != 1:
            raise ValueError(f"group '{name}': differing generator counts {[len(g) for g in gens]}")
        elements = closure(gens, name, max_order)
        return cls(
            [e[0] for e in elements],
            [e[1] for e in elements],
            [e[2] for e in elements],
            action_type,
            name,
            simulator=simulator,
            unchecked_reason=unchecked_reason,
        )

    # ----------------------------------------------------------------- what a network needs
    @property
    def network_group(self) -> GroupSpec:
        """
        The group acting on an equivariant convolutional network's features: the regular representation (one copy per
        channel of features) and the actions.
        """
        return self._network_group

    @property
    def order(self) -> int:
        """Number of group elements."""
        return self.grid.order

    @property
    def obs_dim(self) -> int:
        """The number of image channels the group acts on (it acts on images of any size with these channels)."""
        return self.channels.dim

    @property
    def action_dim(self) -> int:
        """Action dimension (number of actions for ``Discrete``)."""
        return self.action.dim

    @property
    def turns(self) -> bool:
        """Whether an element swaps the two spatial axes (a quarter turn or a diagonal mirror): square images only."""
        return bool((self.grid.matrices[:, 0, 0] == 0).any())

    def rotation(self, theta: float) -> np.ndarray:
        raise ValueError(f"group '{self.name}' is a finite group of image transforms; it has no continuous rotation")

    def action_permutations(self) -> np.ndarray:
        """For ``Discrete``: ``perm[g, a]`` is the action that element g maps action a to."""
        return self._network_group.action_permutations()

    def stacked(self, n_stack: int) -> ImageGroupSpec:
        """
        The group acting on ``n_stack`` frames stacked along the channel axis (SB3's ``VecFrameStack`` on images): every
        element acts on each frame's channels alike.

        :param n_stack: Frames per observation
        """
        if isinstance(n_stack, bool) or not isinstance(n_stack, int) or n_stack < 1:
            raise ValueError(f"n_stack must be a positive integer, not {n_stack!r}")
        eye = np.eye(n_stack)
        return ImageGroupSpec(
            self.grid.matrices,
            [np.kron(eye, c) for c in self.channels.matrices],
            self.action.matrices,
            self.action_type,
            f"{self.name}x{n_stack}",
            unchecked_reason=self.unchecked_reason
            or f"'{self.name}' over {n_stack} stacked frames: check the single-frame group '{self.name}'",
        )

    # ----------------------------------------------------------------- acting on arrays
    def layout(self, shape: Sequence[int]) -> Layout:
        """
        Whether images of this shape (the last three axes) hold their channels last (``"hwc"``, as envs produce them)
        or first (``"chw"``, as SB3's ``VecTransposeImage`` gives them to a policy); ``ValueError`` if neither axis holds
        the group's channels, or both could.

        :param shape: An image's or a batch's shape
        """
        c = self.obs_dim
        if len(shape) < 3:
            raise ValueError(f"group '{self.name}' acts on images (H, W, C) or (C, H, W), not on shape {tuple(shape)}")
        last, first = shape[-1] == c, shape[-3] == c
        if last == first:
            what = "both" if last else "neither"
            raise ValueError(
                f"group '{self.name}' acts on images with {c} channels, and in shape {tuple(shape[-3:])} {what} the first "
                "and the last axis could hold them"
            )
        return "hwc" if last else "chw"

    def transform_obs(self, element: int, obs: np.ndarray) -> np.ndarray:
        """
        Apply element ``g`` to a batch of images, channels last or first (see ``layout``), in the images' dtype.

        :param element: Index of the group element
        :param obs: Images, shape (..., H, W, C) or (..., C, H, W)
        """
        obs = np.asarray(obs)
        chw = self.layout(obs.shape) == "chw"
        images = np.moveaxis(obs, -3, -1) if chw else obs
        *batch, rows, cols, c = images.shape
        source = grid_source(self.grid.matrices[element], (rows, cols))
        moved = images.reshape(*batch, rows * cols, c)[..., source, :]
        # a swap of the axes needs a square grid (grid_source), so the shape is unchanged
        moved = self.channels.apply(element, moved).reshape(*batch, rows, cols, c)
        return np.moveaxis(moved, -1, -3) if chw else moved

    def transform_action(self, element: int, action: np.ndarray) -> np.ndarray:
        """
        Apply element ``g`` to a batch of actions: ``G_g a`` for ``Box`` actions, the permuted index for ``Discrete``.

        :param element: Index of the group element
        :param action: Actions, (..., action_dim) for ``Box``, integer indices for ``Discrete``
        """
        return self._network_group.transform_action(element, action)

    def transform_mask(self, element: int, mask: np.ndarray) -> np.ndarray:
        """
        Apply ``P_g`` to a batch of ``Discrete`` action masks (see ``GroupSpec.transform_mask``).

        :param element: Index of the group element
        :param mask: Masks, shape (..., n)
        """
        return self._network_group.transform_mask(element, mask)

    # ----------------------------------------------------------------- validation
    def check_spaces(self, observation_space: spaces.Space, action_space: spaces.Space) -> None:
        """
        ``ValueError`` unless the group acts on these spaces: a ``Box`` image (H, W, C) or (C, H, W) with the group's
        channels, square if an element swaps the axes, with bounds the group maps onto themselves, and the group's
        actions.

        :param observation_space: The image space
        :param action_space: The action space
        """
        if isinstance(observation_space, spaces.Dict):
            raise ValueError(
                f"group '{self.name}' acts on one image, but the observation space is a Dict (keys "
                f"{', '.join(observation_space.spaces)}): wrap the env so that it gives the image alone (MiniGrid: "
                "ImgObsWrapper)"
            )
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 3:
            raise ValueError(
                f"group '{self.name}' acts on images of shape (H, W, C) or (C, H, W), but the observation space is "
                f"{observation_space}"
            )
        shape = observation_space.shape
        layout = self.layout(shape)
        rows, cols = shape[:2] if layout == "hwc" else shape[1:]
        if self.turns and rows != cols:
            raise ValueError(
                f"group '{self.name}' turns the pixel grid a quarter turn (or mirrors it on a diagonal), which needs "
                f"square images, but they are {rows} x {cols}: use a group of flips only"
            )
        if np.issubdtype(observation_space.dtype, np.unsignedinteger) and (self.channels.matrices < 0).any():
            raise ValueError(
                f"group '{self.name}' negates channels, but the images hold {observation_space.dtype} pixels, which "
                "cannot be negated: use channel permutations"
            )
        low, high = observation_space.low.astype(np.float64), observation_space.high.astype(np.float64)
        for g in range(self.order):
            moved_low, moved_high = self.transform_obs(g, low), self.transform_obs(g, high)
            if not (
                np.array_equal(np.minimum(moved_low, moved_high), low)
                and np.array_equal(np.maximum(moved_low, moved_high), high)
            ):
                raise ValueError(
                    f"group '{self.name}': element {g} does not map the observation bounds onto themselves; "
                    "give pixels of one channel orbit the same bounds"
                )
        self._network_group._check_actions(action_space)

    # ----------------------------------------------------------------- records
    def to_record(self) -> GroupRecord:
        """What a policy needs of the group, as JSON-friendly data: name, action type, grid, channel, action matrices."""
        return {
            "name": self.name,
            "kind": "image",
            "action_type": self.action_type,
            "grid": self.grid.matrices.tolist(),
            "channels": self.channels.matrices.tolist(),
            "action": self.action.matrices.tolist(),
        }

    @classmethod
    def from_record(cls, record: GroupRecord) -> ImageGroupSpec:
        """
        The group of a ``to_record`` record (validated as any other).

        :param record: The record
        """
        missing = {"name", "action_type", "grid", "channels", "action"} - set(record)
        if missing:
            raise ValueError(f"an image group record needs {', '.join(sorted(missing))}; it has {', '.join(sorted(record))}")
        return cls(
            np.asarray(record["grid"]),
            np.asarray(record["channels"]),
            np.asarray(record["action"]),
            record["action_type"],
            record["name"],
        )

    def same_matrices(self, other: object) -> bool:
        """Whether ``other`` is an image group with exactly these grid, channel and action matrices, in the same order."""
        return (
            isinstance(other, ImageGroupSpec)
            and self.action_type == other.action_type
            and all(
                np.array_equal(a.matrices, b.matrices)
                for a, b in ((self.grid, other.grid), (self.channels, other.channels), (self.action, other.action))
            )
        )

    def __repr__(self) -> str:
        return (
            f"ImageGroupSpec(name={self.name!r}, order={self.order}, channels={self.obs_dim}, "
            f"action_dim={self.action_dim}, action_type={self.action_type!r})"
        )

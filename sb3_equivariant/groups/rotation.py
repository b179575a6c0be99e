"""
``RotationSpec``: the continuous rotation group SO(2) of an environment, or O(2) with a reflection, acting on
observations, actions and simulator states by turning declared coordinate pairs (numpy only).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from gymnasium import spaces

from sb3_equivariant.groups.representation import MATRIX_ATOL, is_signed_permutation
from sb3_equivariant.groups.spec import SIMULATORS, GroupSpec, check_flat_box
from sb3_equivariant.groups.symmetry import ActionType, GroupRecord, Pair, Symmetry, record_matrix


def _pairs(pairs: Sequence[Sequence[int]], dim: int, what: str, name: str) -> list[Pair]:
    """Coordinate pairs, checked: two distinct indices in ``range(dim)`` each, no index in two pairs."""
    out: list[Pair] = []
    used: dict[int, Pair] = {}
    for pair in pairs:
        if len(pair) != 2 or not all(isinstance(i, (int, np.integer)) and not isinstance(i, bool) for i in pair):
            raise ValueError(f"group '{name}': {what} pair {tuple(pair)!r} is not two integer indices (x, y)")
        x, y = int(pair[0]), int(pair[1])
        if x == y or not (0 <= x < dim and 0 <= y < dim):
            raise ValueError(
                f"group '{name}': {what} pair ({x}, {y}) needs two different indices below the {what} size, {dim}"
            )
        for i in (x, y):
            if i in used:
                raise ValueError(f"group '{name}': {what} index {i} is in pairs {used[i]} and ({x}, {y}); list it once")
            used[i] = (x, y)
        out.append((x, y))
    return out


def rotation_block_matrix(dim: int, pairs: Sequence[Pair], theta: float) -> np.ndarray:
    """
    The (dim, dim) matrix that turns every ``(x, y)`` pair counter-clockwise by ``theta`` and keeps the other
    coordinates.

    :param dim: Size of the vector
    :param pairs: The rotating pairs
    :param theta: Angle in radians
    """
    m = np.eye(dim)
    c, s = np.cos(theta), np.sin(theta)
    for x, y in pairs:
        m[x, x], m[x, y], m[y, x], m[y, y] = c, -s, s, c
    return m


class RotationSpec(Symmetry):
    """
    The rotation group SO(2) acting on an environment: the rotation by any angle ``theta`` turns every declared
    2-vector of the observation counter-clockwise by ``theta`` (positions, velocities, and angle pairs
    ``(cos q, sin q)``, whose angle it shifts to ``q + theta``) and every declared 2-vector of the action; all other
    entries are invariant. With a reflection it is O(2).

    Policies are made exact at every angle by a canonical frame: the observation pair ``frame`` has an angle
    ``phi``; every rotating pair is turned by ``-phi`` (the frame pair becomes ``(r, 0)``), a network runs on that
    canonical observation, and rotating action pairs are turned back by ``phi``. An angle pair is a frame defined
    everywhere; a position is not, at the origin: there the policy sees only the invariant entries and its rotating
    actions are zero (exact, but blind to the other rotating pairs at that point).

    O(2) adds the reflection ``sigma`` across the frame's x axis: it keeps x and negates y of every rotating pair, and
    acts on the invariant entries as the given signed permutations. It maps canonical observations to canonical
    observations, so the network on them is a mirror-equivariant one (``inner``, a two-element ``GroupSpec``).

    :param obs_dim: Observation size
    :param action_dim: Action size (number of actions for ``Discrete``)
    :param frame: The observation pair that defines the frame; one of ``obs_angles`` or ``obs_vectors``
    :param obs_angles: Observation pairs ``(cos q, sin q)`` of an angle the rotation shifts
    :param obs_vectors: Observation pairs ``(x, y)`` of a planar vector the rotation turns
    :param action_vectors: Action pairs the rotation turns (``Box`` actions with equal, symmetric bounds on both)
    :param action_type: ``"box"`` or ``"discrete"`` (discrete actions are invariant to rotations)
    :param name: Name used in messages and the registry
    :param reflection_obs: O(2): the reflection's observation matrix (a signed permutation)
    :param reflection_action: O(2): the reflection's action matrix (a signed permutation; a permutation for
        ``Discrete``)
    :param simulator: How ``check_symmetry`` reads and sets the simulator state (see ``GroupSpec``), or ``None``
    :param state_dim: Size of the simulator state vector (with ``simulator``)
    :param state_angles: Raw simulator-state coordinates held as ``(cos q, sin q)`` pairs (see ``GroupSpec``)
    :param state_pairs: The rotating pairs of the simulator state vector
    :param reflection_state: O(2): the reflection's simulator-state matrix
    :param unchecked_reason: For a group without a simulator: why the dynamics cannot be checked, reported by
        ``check_symmetry``
    """

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        frame: Pair,
        *,
        obs_angles: Sequence[Pair] = (),
        obs_vectors: Sequence[Pair] = (),
        action_vectors: Sequence[Pair] = (),
        action_type: ActionType = "box",
        name: str = "custom",
        reflection_obs: np.ndarray | None = None,
        reflection_action: np.ndarray | None = None,
        simulator: str | None = None,
        state_dim: int | None = None,
        state_angles: Sequence[int] = (),
        state_pairs: Sequence[Pair] = (),
        reflection_state: np.ndarray | None = None,
        unchecked_reason: str | None = None,
    ) -> None:
        if action_type not in ("box", "discrete"):
            raise ValueError(f"action_type must be 'box' or 'discrete', not {action_type!r}")
        if simulator is not None and simulator not in SIMULATORS:
            raise ValueError(f"unknown simulator {simulator!r}; expected one of {SIMULATORS}")
        if (simulator is None) != (state_dim is None):
            raise ValueError(f"group '{name}': simulator and state_dim must be given together (or neither)")
        if (reflection_obs is None) != (reflection_action is None):
            raise ValueError(f"group '{name}': give reflection_obs and reflection_action together (O(2)), or neither (SO(2))")
        self.name = name
        self.action_type: ActionType = action_type
        self._obs_dim, self._action_dim = int(obs_dim), int(action_dim)
        self.obs_angles = _pairs(obs_angles, self.obs_dim, "observation", name)
        self.obs_vectors = _pairs(obs_vectors, self.obs_dim, "observation", name)
        self.obs_pairs = _pairs([*self.obs_angles, *self.obs_vectors], self.obs_dim, "observation", name)
        self.action_pairs = _pairs(action_vectors, self.action_dim, "action", name)
        if action_type == "discrete" and self.action_pairs:
            raise ValueError(f"group '{name}': Discrete actions cannot rotate; rotating action pairs need Box actions")
        self.frame: Pair = _pairs([frame], self.obs_dim, "frame", name)[0]
        if self.frame not in self.obs_pairs:
            raise ValueError(
                f"group '{name}': the frame {self.frame} is not one of the declared observation pairs "
                f"{self.obs_pairs}; declare it in obs_angles or obs_vectors"
            )
        self.simulator = simulator
        self.unchecked_reason = unchecked_reason
        self.state_angles = tuple(int(i) for i in state_angles)
        self.state_dim = None if state_dim is None else int(state_dim)
        self.state_pairs = [] if state_dim is None else _pairs(state_pairs, int(state_dim), "simulator-state", name)
        self.reflection: dict[str, np.ndarray] | None = None
        if reflection_obs is not None:
            self.reflection = {
                "observation": self._reflection(reflection_obs, self.obs_dim, self.obs_pairs, "observation"),
                "action": self._reflection(reflection_action, self.action_dim, self.action_pairs, "action"),
            }
            if self.state_dim is not None:
                if reflection_state is None:
                    raise ValueError(f"group '{name}': an O(2) group with a simulator needs reflection_state")
                self.reflection["simulator-state"] = self._reflection(
                    reflection_state, self.state_dim, self.state_pairs, "simulator-state"
                )
        self.inner = self._inner_group()

    def _reflection(self, matrix: np.ndarray | None, dim: int, pairs: list[Pair], what: str) -> np.ndarray:
        """The reflection's matrix of one kind, checked: a signed permutation that keeps x and negates y of each pair."""
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape != (dim, dim):
            raise ValueError(f"group '{self.name}': the reflection's {what} matrix has shape {m.shape}, not ({dim}, {dim})")
        if not is_signed_permutation(m) or not np.allclose(m @ m, np.eye(len(m)), atol=MATRIX_ATOL):
            raise ValueError(f"group '{self.name}': the reflection's {what} matrix is not a signed permutation with M M = I")
        if what == "action" and self.action_type == "discrete" and not is_signed_permutation(m, allow_signs=False):
            raise ValueError(f"group '{self.name}': the reflection's action matrix must permute the Discrete actions")
        for x, y in pairs:
            if not (np.isclose(m[x, x], 1.0) and np.isclose(m[y, y], -1.0)):
                raise ValueError(
                    f"group '{self.name}': the reflection does not keep x and negate y of the rotating {what} pair "
                    f"({x}, {y}); the reflection across the frame's x axis acts on every rotating pair as diag(1, -1)"
                )
        return m

    def _inner_group(self) -> GroupSpec:
        """The finite group acting on canonical observations and actions: trivial (SO(2)), or the reflection (O(2))."""
        if self.reflection is None:
            return GroupSpec.trivial_group(self.obs_dim, self.action_dim, self.action_type)
        return GroupSpec(
            [np.eye(self.obs_dim), self.reflection["observation"]],
            [np.eye(self.action_dim), self.reflection["action"]],
            self.action_type,
            name=f"{self.name}/reflection",
        )

    # ----------------------------------------------------------------- the group's elements
    @property
    def obs_dim(self) -> int:
        """Observation dimension."""
        return self._obs_dim

    @property
    def action_dim(self) -> int:
        """Action dimension (number of actions for ``Discrete``)."""
        return self._action_dim

    @property
    def network_group(self) -> GroupSpec:
        """The finite group of the networks on canonical observations (``inner``)."""
        return self.inner

    @property
    def group_name(self) -> str:
        """``"O(2)"`` with a reflection, else ``"SO(2)"``."""
        return "SO(2)" if self.reflection is None else "O(2)"

    def rotation(self, theta: float) -> np.ndarray:
        """
        The observation matrix of the rotation by ``theta``.

        :param theta: Angle in radians
        """
        return rotation_block_matrix(self.obs_dim, self.obs_pairs, theta)

    def action_rotation(self, theta: float) -> np.ndarray:
        """
        The action matrix of the rotation by ``theta`` (the identity for ``Discrete`` actions).

        :param theta: Angle in radians
        """
        return rotation_block_matrix(self.action_dim, self.action_pairs, theta)

    def state_rotation(self, theta: float) -> np.ndarray:
        """
        The simulator-state matrix of the rotation by ``theta``.

        :param theta: Angle in radians
        """
        if self.state_dim is None:
            raise ValueError(f"group '{self.name}' has no simulator state")
        return rotation_block_matrix(self.state_dim, self.state_pairs, theta)

    def element(self, theta: float, reflected: bool = False) -> dict[str, np.ndarray]:
        """
        The matrices of the element ``rotation(theta)`` (after the reflection if ``reflected``): ``"observation"``,
        ``"action"``, ``"std"`` (how a per-dimension standard deviation moves: only the reflection permutes it; a
        rotating action pair has one standard deviation, or one in the canonical frame), and ``"simulator-state"``
        when the group has a simulator.

        :param theta: Angle in radians
        :param reflected: Whether the reflection acts first (O(2) only)
        """
        if reflected and self.reflection is None:
            raise ValueError(f"group '{self.name}' is SO(2): it has no reflection")
        out = {"observation": self.rotation(theta), "action": self.action_rotation(theta), "std": np.eye(self.action_dim)}
        if self.state_dim is not None:
            out["simulator-state"] = self.state_rotation(theta)
        if reflected:
            assert self.reflection is not None
            for what, m in self.reflection.items():
                out[what] = out[what] @ m
            out["std"] = np.abs(self.reflection["action"])
        return out

    @staticmethod
    def random_angles(n: int, seed: int = 0) -> np.ndarray:
        """
        ``n`` angles drawn uniformly from [0, 2 pi) (not a grid).

        :param n: How many
        :param seed: Seed of the draw
        """
        return np.random.default_rng(seed).uniform(0.0, 2 * np.pi, size=n)

    def sample_elements(self, n: int, seed: int = 0) -> list[dict[str, np.ndarray]]:
        """
        ``n`` elements at ``random_angles``; for O(2) every other one reflected.

        :param n: How many
        :param seed: Seed of the angles
        """
        angles = self.random_angles(n, seed)
        return [self.element(float(theta), self.reflection is not None and k % 2 == 1) for k, theta in enumerate(angles)]

    @property
    def frame_can_vanish(self) -> bool:
        """Whether the frame pair is a vector (zero at the origin, where the frame is undefined) and not an angle pair."""
        return self.frame not in self.obs_angles

    def pair_of(self, index: int) -> Pair | None:
        """The declared observation pair holding an observation index, if any."""
        return next((pair for pair in self.obs_pairs if index in pair), None)

    # ----------------------------------------------------------------- env spaces and records
    def check_spaces(self, observation_space: spaces.Space, action_space: spaces.Space) -> None:
        """
        Check that this group fits an environment's spaces; ``ValueError`` with the reason otherwise.

        :param observation_space: A flat ``Box`` of size ``obs_dim``
        :param action_space: ``Box`` of size ``action_dim`` whose rotating pairs have equal, symmetric bounds (and
            whose bounds the reflection maps onto themselves), or ``Discrete(action_dim)``
        """
        box = check_flat_box(observation_space, f"group '{self.name}'")
        if box.shape[0] != self.obs_dim:
            raise ValueError(
                f"group '{self.name}' acts on {self.obs_dim}-dimensional observations, "
                f"but the observation space has shape {observation_space.shape}"
            )
        self.inner.check_spaces(observation_space, action_space)  # action type, size and the reflection's bounds
        if isinstance(action_space, spaces.Box):
            low, high = action_space.low.astype(np.float64), action_space.high.astype(np.float64)
            for x, y in self.action_pairs:
                if not (np.allclose(low[[x, y]], -high[[x, y]]) and np.isclose(high[x], high[y])):
                    raise ValueError(
                        f"group '{self.name}': the rotating action pair ({x}, {y}) has bounds [{low[[x, y]]}, "
                        f"{high[[x, y]]}]; a rotating pair needs equal bounds, symmetric about 0"
                    )

    def to_record(self) -> GroupRecord:
        """What a policy needs of the group, as JSON-friendly data (model files keep it)."""
        record: GroupRecord = {
            "kind": "rotation",
            "name": self.name,
            "action_type": self.action_type,
            "obs_dim": self.obs_dim,
            "action_dim": self.action_dim,
            "frame": list(self.frame),
            "obs_angles": [list(p) for p in self.obs_angles],
            "obs_vectors": [list(p) for p in self.obs_vectors],
            "action_vectors": [list(p) for p in self.action_pairs],
        }
        if self.reflection is not None:
            record["reflection_obs"] = self.reflection["observation"].tolist()
            record["reflection_action"] = self.reflection["action"].tolist()
        return record

    @classmethod
    def from_record(cls, record: GroupRecord) -> RotationSpec:
        """
        The group of a ``to_record`` record (validated as any other).

        :param record: The record
        """
        needed = {"name", "action_type", "obs_dim", "action_dim", "frame", "obs_angles", "obs_vectors", "action_vectors"}
        missing = needed - set(record)
        if missing:
            raise ValueError(f"a rotation group record needs {', '.join(sorted(missing))}")
        return cls(
            record["obs_dim"],
            record["action_dim"],
            (record["frame"][0], record["frame"][1]),
            obs_angles=[(a, b) for a, b in record["obs_angles"]],
            obs_vectors=[(a, b) for a, b in record["obs_vectors"]],
            action_vectors=[(a, b) for a, b in record["action_vectors"]],
            action_type=record["action_type"],
            name=record["name"],
            reflection_obs=record_matrix(record.get("reflection_obs")),
            reflection_action=record_matrix(record.get("reflection_action")),
        )

    def same_matrices(self, other: object) -> bool:
        """Whether ``other`` is the same group acting in the same way (as its record says)."""
        return isinstance(other, RotationSpec) and self.to_record() == {**other.to_record(), "name": self.name}

    def __repr__(self) -> str:
        return (
            f"RotationSpec(name={self.name!r}, group={self.group_name}, obs_dim={self.obs_dim}, "
            f"action_dim={self.action_dim}, frame={self.frame})"
        )

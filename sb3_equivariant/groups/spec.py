"""``GroupSpec``: a finite symmetry of an environment, given by observation and action matrices (numpy only)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_equivariant.groups.elements import as_matrices, closure, multiplication_table, validate_matrices
from sb3_equivariant.groups.keys import KeyLayout
from sb3_equivariant.groups.representation import MATRIX_ATOL, Representation
from sb3_equivariant.groups.symmetry import ActionType, GroupRecord, Symmetry, record_matrix

#: How a spec's simulator-state matrices reach the simulator: ``"classic"`` sets ``env.unwrapped.state``
#: (CartPole, Acrobot, Pendulum), ``"mujoco"`` calls ``env.unwrapped.set_state(qpos, qvel)``, ``"maze"`` sets the
#: agent's state and the goal of a gymnasium-robotics maze (PointMaze, AntMaze).
SIMULATORS = ("classic", "mujoco", "maze")
#: What ``GroupSpec.with_clock`` appends to a group's name; the registry gives ``NAME+clock`` for every group ``NAME``
CLOCK_SUFFIX = "+clock"


def rotation_matrix(generator: np.ndarray, theta: float) -> np.ndarray:
    """
    ``expm(theta A)`` for a real skew-symmetric ``A`` (an orthogonal matrix), from the eigendecomposition of the
    Hermitian matrix ``iA``. Entries within 1e-12 of -1, 0 or 1 are set to them exactly, so that rotations by
    multiples of 90 degrees are exact signed permutations (equivariant layers then assemble their weights by a gather).

    :param generator: Skew-symmetric matrix ``A``
    :param theta: Angle
    """
    eigenvalues, vectors = np.linalg.eigh(1j * generator)
    matrix = ((vectors * np.exp(-1j * theta * eigenvalues)) @ vectors.conj().T).real
    rounded = np.round(matrix)
    return np.where(np.abs(matrix - rounded) < 1e-12, rounded, matrix)


def check_flat_box(observation_space: spaces.Space, who: str) -> spaces.Box:
    """The space, which must be a flat ``Box`` (what the groups act on): ``ValueError`` naming it otherwise."""
    if isinstance(observation_space, spaces.Box) and len(observation_space.shape) == 1:
        return observation_space
    kind = type(observation_space).__name__
    if isinstance(observation_space, spaces.Box):
        kind = f"multi-dimensional Box (shape {observation_space.shape}: an image?)"
    raise ValueError(
        f"{who} needs a flat Box observation space, but this one is {kind}: {observation_space}. Flatten it first "
        "(e.g. gymnasium.wrappers.FlattenObservation, for a group written for the flat vector)"
    )


def _check_options(name: str, action_type: str, simulator: str | None, has_states: bool, has_angles: bool) -> None:
    """``ValueError`` for ``GroupSpec`` options that do not go together."""
    if action_type not in ("box", "discrete"):
        raise ValueError(f"action_type must be 'box' or 'discrete', not {action_type!r}")
    if has_states != (simulator is not None):
        raise ValueError("state_matrices and simulator must be given together (or neither)")
    if simulator is not None and simulator not in SIMULATORS:
        raise ValueError(f"unknown simulator {simulator!r}; expected one of {SIMULATORS}")
    if has_angles and not has_states:
        raise ValueError(f"group '{name}': state_angles need state_matrices and simulator")


class GroupSpec(Symmetry):
    """
    A finite symmetry group of an environment: per element an observation matrix ``F_g`` and an action matrix ``G_g``.

    Element 0 must be the identity. The matrices must be orthogonal and closed under multiplication with one
    multiplication table shared by observation, action (and simulator-state) matrices. ``Box`` action matrices must
    be signed permutations (so that clipping and tanh commute with them); ``Discrete(n)`` action matrices must be
    n x n permutations, acting on one-hot actions. Every violation raises a ``ValueError`` naming the element.

    A group of ``Dict`` observations acts key by key: give ``obs_matrices`` as a mapping from each key to its matrices
    (one per element); the observation matrix is then their block-diagonal sum in sorted key order (``KeyLayout``),
    the order in which the policies concatenate the keys. ``achieved_goal`` and ``desired_goal`` must share one
    representation (HER writes one into the other).

    :param obs_matrices: One (obs_dim, obs_dim) matrix per element, or for ``Dict`` observations a mapping from each
        key to one matrix per element
    :param action_matrices: One (action_dim, action_dim) matrix per element (n x n for ``Discrete(n)``)
    :param action_type: ``"box"`` or ``"discrete"``
    :param name: Name used in messages and the registry
    :param state_matrices: Optional, one matrix per element acting on the simulator state
        (used by ``check_symmetry``)
    :param simulator: How the simulator state is read and set, one of ``SIMULATORS``; required with ``state_matrices``
    :param state_angles: Simulator-state coordinates that are unbounded angles (hinge joints that turn freely): the
        state vector the ``state_matrices`` act on holds ``(cos q, sin q)`` in place of each, so that a rotation of
        the joint is linear (Reacher's shoulder). Indices into the raw state (``concatenate(qpos, qvel)``)
    :param rotation_generator: For a cyclic subgroup C_N of SO(2): the skew-symmetric (obs_dim, obs_dim) matrix ``A``
        with ``F(theta) = expm(theta A)`` the observation rotation by any angle, and ``F_g = F(2 pi k / N)`` for the
        elements. Actions must be unchanged by the rotation (``G_g = I``; a continuous family of signed
        permutations is constant). Used to measure equivariance between the grid angles (``rotation``)
    :param unchecked_reason: For a spec without simulator-state matrices: why the dynamics cannot be checked,
        reported by ``check_symmetry``
    :param obs_keys: ``(key, size)`` pairs in concatenation order, for block-diagonal ``obs_matrices`` of ``Dict``
        observations given whole (as a record keeps them); not needed with a mapping
    """

    def __init__(
        self,
        obs_matrices: Sequence[np.ndarray] | np.ndarray | Mapping[str, Sequence[np.ndarray] | np.ndarray],
        action_matrices: Sequence[np.ndarray] | np.ndarray,
        action_type: ActionType = "box",
        name: str = "custom",
        *,
        state_matrices: Sequence[np.ndarray] | np.ndarray | None = None,
        simulator: str | None = None,
        state_angles: Sequence[int] = (),
        rotation_generator: np.ndarray | None = None,
        unchecked_reason: str | None = None,
        obs_keys: Sequence[tuple[str, int]] | None = None,
    ) -> None:
        self.keys: KeyLayout | None = None
        if isinstance(obs_matrices, Mapping):
            self.keys, obs_matrices = KeyLayout.assemble(obs_matrices, f"group '{name}': observation matrices")
        elif obs_keys is not None:
            self.keys = KeyLayout(obs_keys)
        _check_options(name, action_type, simulator, state_matrices is not None, bool(state_angles))
        self.name = name
        self.action_type: ActionType = action_type
        self.simulator = simulator
        self.state_angles = tuple(int(i) for i in state_angles)
        self.unchecked_reason = unchecked_reason

        parts = {"observation": as_matrices(obs_matrices, "observation"), "action": as_matrices(action_matrices, "action")}
        if state_matrices is not None:
            parts["simulator-state"] = as_matrices(state_matrices, "simulator-state")
        counts = {what: len(ms) for what, ms in parts.items()}
        if len(set(counts.values())) != 1:
            raise ValueError(f"group '{name}': differing element counts {counts}; give one matrix of each kind per element")
        stacks = {what: np.stack(ms) for what, ms in parts.items()}
        validate_matrices(stacks, name, action_type)
        if self.keys is not None:
            self.keys.validate(stacks["observation"], name)
        table = multiplication_table(stacks, name)

        self.table = table
        self.obs = Representation(stacks["observation"], table, "obs")
        self.action = Representation(stacks["action"], table, "action")
        self.state = Representation(stacks["simulator-state"], table, "state") if state_matrices is not None else None
        self.regular = self.obs.regular()
        self.trivial = self.obs.trivial()
        self.inverse = np.array([int(np.flatnonzero(row == 0)[0]) for row in table])
        self.rotation_generator = None
        if rotation_generator is not None:
            self.rotation_generator = self._validate_rotation(np.asarray(rotation_generator, dtype=np.float64))

    def _validate_rotation(self, generator: np.ndarray) -> np.ndarray:
        """The generator, checked: every element is a rotation by a multiple of 2 pi / order and leaves actions be."""
        d = self.obs_dim
        if generator.shape != (d, d) or not np.allclose(generator, -generator.T, atol=MATRIX_ATOL):
            raise ValueError(
                f"group '{self.name}': rotation_generator must be a skew-symmetric {d}x{d} matrix (A^T = -A), "
                f"got shape {generator.shape}"
            )
        grid = 2 * np.pi * np.arange(self.order) / self.order
        rotations = np.stack([rotation_matrix(generator, theta) for theta in grid])
        for g in range(self.order):
            found = np.flatnonzero(np.all(np.isclose(rotations, self.obs.matrices[g], atol=MATRIX_ATOL), axis=(1, 2)))
            if not len(found):
                raise ValueError(
                    f"group '{self.name}': the observation matrix of element {g} is not expm(2 pi k / {self.order} A) "
                    "for any k; the rotation_generator does not generate this cyclic group"
                )
            if not np.allclose(self.action.matrices[g], np.eye(self.action_dim), atol=MATRIX_ATOL):
                raise ValueError(
                    f"group '{self.name}': element {g} changes the actions, but a rotation group's elements must leave "
                    "them unchanged (G_g = I)"
                )
        return generator

    def rotation(self, theta: float) -> np.ndarray:
        """
        The observation matrix of the rotation by ``theta`` (any angle, not only the grid's), for a spec with a
        ``rotation_generator``; actions are unchanged by it.

        :param theta: Angle in radians
        """
        if self.rotation_generator is None:
            raise ValueError(f"group '{self.name}' is not a subgroup of a rotation group: it has no rotation_generator")
        return rotation_matrix(self.rotation_generator, theta)

    # ----------------------------------------------------------------- construction helpers
    @classmethod
    def from_generators(
        cls,
        obs_generators: Sequence[np.ndarray] | Mapping[str, Sequence[np.ndarray]],
        action_generators: Sequence[np.ndarray],
        action_type: ActionType = "box",
        name: str = "custom",
        *,
        state_generators: Sequence[np.ndarray] | None = None,
        simulator: str | None = None,
        max_order: int = 256,
        **options,
    ) -> GroupSpec:
        """
        Build a spec from generators: the identity comes first, then every product of generators.

        :param obs_generators: Observation matrix of each generator, or for ``Dict`` observations a mapping from each key
            to its matrix of each generator
        :param action_generators: Action matrix of each generator
        :param action_type: ``"box"`` or ``"discrete"``
        :param name: Name of the group
        :param state_generators: Simulator-state matrix of each generator (optional)
        :param simulator: How the simulator state is read and set (with ``state_generators``)
        :param max_order: Largest group accepted; the closure stops with a ``ValueError`` past it
        :param options: Further ``GroupSpec`` arguments (``state_angles``, ``rotation_generator``, ``unchecked_reason``)
        """
        if isinstance(obs_generators, Mapping):
            layout, obs_generators = KeyLayout.assemble(obs_generators, f"group '{name}': observation generators")
            options["obs_keys"] = layout.keys
        gens = [as_matrices(obs_generators, "observation generator"), as_matrices(action_generators, "action generator")]
        if state_generators is not None:
            gens.append(as_matrices(state_generators, "simulator-state generator"))
        if len({len(g) for g in gens}) != 1:
            raise ValueError(f"group '{name}': differing generator counts {[len(g) for g in gens]}")
        elements = closure(gens, name, max_order)
        return cls(
            [e[0] for e in elements],
            [e[1] for e in elements],
            action_type=action_type,
            name=name,
            state_matrices=[e[2] for e in elements] if state_generators is not None else None,
            simulator=simulator,
            **options,
        )

    @classmethod
    def trivial_group(cls, obs_dim: int, action_dim: int, action_type: ActionType = "box") -> GroupSpec:
        """
        The one-element group: equivariant networks built with it are plain networks.

        :param obs_dim: Observation dimension
        :param action_dim: Action dimension (number of actions for ``Discrete``)
        :param action_type: ``"box"`` or ``"discrete"``
        """
        return cls([np.eye(obs_dim)], [np.eye(action_dim)], action_type=action_type, name="trivial")

    # ----------------------------------------------------------------- validation
    def stacked(self, n_stack: int) -> GroupSpec:
        """
        The group acting on ``n_stack`` frames of observations side by side (``VecFrameStack(n_stack)`` on flat
        observations): every element acts on each frame alike, ``kron(I, F_g)``; actions as before.

        :param n_stack: Frames per observation
        """
        if isinstance(n_stack, bool) or not isinstance(n_stack, int) or n_stack < 1:
            raise ValueError(f"n_stack must be a positive integer, not {n_stack!r}")
        self._flat_only("a stack of frames")
        eye = np.eye(n_stack)
        generator = None if self.rotation_generator is None else np.kron(eye, self.rotation_generator)
        return GroupSpec(
            [np.kron(eye, f) for f in self.obs.matrices],
            self.action.matrices,
            self.action_type,
            f"{self.name}x{n_stack}",
            rotation_generator=generator,
        )

    def with_clock(self, shifted: Sequence[int] | None = None) -> GroupSpec:
        """
        The group of the env with a gait clock (``sb3_equivariant.wrappers.GaitClock``): the observation (and the
        simulator state) gain the two entries ``(cos phi, sin phi)``, which the ``shifted`` elements negate (the phase
        moves by half a period, ``phi -> phi + pi``) and the others keep. A mirror that shifts the clock leaves no state
        equal to its own image, so an equivariant policy can break the left/right tie of a symmetric body, while what
        the left leg does now, the right leg does half a period later, exactly.

        :param shifted: Elements that shift the clock by half a period (they must form, with the identity kept, a
            homomorphism onto the two-element group: the spec is validated as any other). Default: the mirror of a
            two-element group (nothing for the trivial group)
        """
        if self.rotation_generator is not None:
            raise ValueError(f"group '{self.name}' is a rotation group: a gait clock is for mirror groups")
        self._flat_only("a gait clock")
        if shifted is None:
            if self.order > 2:
                raise ValueError(
                    f"group '{self.name}' has {self.order} elements: say which of them shift the gait clock by half a "
                    "period, with_clock(shifted=[...])"
                )
            shifted = range(1, self.order)
        shifting = set(int(g) for g in shifted)
        if not shifting <= set(range(1, self.order)):
            raise ValueError(f"shifted must list non-identity elements of group '{self.name}' (1 to {self.order - 1})")

        def extended(matrices: np.ndarray) -> list[np.ndarray]:
            out: list[np.ndarray] = []
            for g, m in enumerate(matrices):
                block = np.zeros((len(m) + 2, len(m) + 2))
                block[: len(m), : len(m)] = m
                block[len(m) :, len(m) :] = -np.eye(2) if g in shifting else np.eye(2)
                out.append(block)
            return out

        return GroupSpec(
            extended(self.obs.matrices),
            self.action.matrices,
            self.action_type,
            f"{self.name}{CLOCK_SUFFIX}",
            state_matrices=None if self.state is None else extended(self.state.matrices),
            simulator=self.simulator,
            state_angles=self.state_angles,
            unchecked_reason=self.unchecked_reason,
        )

    def _flat_only(self, what: str) -> None:
        """``ValueError`` for a group of ``Dict`` observations: ``what`` is built for flat ones."""
        if self.keys is not None:
            raise ValueError(
                f"group '{self.name}' acts on Dict observations (keys {', '.join(self.keys.names)}): {what} is "
                "built for flat observations"
            )

    # ----------------------------------------------------------------- records (model files, settings)
    def to_record(self) -> GroupRecord:
        """
        What a policy needs of the group, as JSON-friendly data: its name, action type, observation and action
        matrices, and the rotation generator if it has one. Model files keep this, so they stay exact wherever loaded.
        """
        record: GroupRecord = {
            "name": self.name,
            "action_type": self.action_type,
            "obs": self.obs.matrices.tolist(),
            "action": self.action.matrices.tolist(),
        }
        if self.rotation_generator is not None:
            record["rotation_generator"] = self.rotation_generator.tolist()
        if self.keys is not None:
            record["obs_keys"] = self.keys.to_record()
        return record

    @classmethod
    def from_record(cls, record: GroupRecord) -> GroupSpec:
        """
        The group of a ``to_record`` record (validated as any other).

        :param record: The record
        """
        missing = {"name", "action_type", "obs", "action"} - set(record)
        if missing:
            raise ValueError(f"a group record needs {', '.join(sorted(missing))}; it has {', '.join(sorted(record))}")
        return cls(
            np.asarray(record["obs"]),
            np.asarray(record["action"]),
            record["action_type"],
            record["name"],
            rotation_generator=record_matrix(record.get("rotation_generator")),
            obs_keys=[(str(key), int(size)) for key, size in record.get("obs_keys", [])] or None,
        )

    def same_matrices(self, other: object) -> bool:
        """Whether ``other`` is a finite group with exactly these observation and action matrices, in the same order."""
        return (
            isinstance(other, GroupSpec)
            and self.action_type == other.action_type
            and (self.keys and self.keys.keys) == (other.keys and other.keys.keys)
            and np.array_equal(self.obs.matrices, other.obs.matrices)
            and np.array_equal(self.action.matrices, other.action.matrices)
        )

    # ----------------------------------------------------------------- properties and actions
    @property
    def network_group(self) -> GroupSpec:
        """The group itself: a network's layers are equivariant to it."""
        return self

    @property
    def order(self) -> int:
        """Number of group elements."""
        return self.obs.order

    @property
    def obs_dim(self) -> int:
        """Observation dimension."""
        return self.obs.dim

    @property
    def action_dim(self) -> int:
        """Action dimension (number of actions for ``Discrete``)."""
        return self.action.dim

    @property
    def abs_action(self) -> Representation:
        """``abs(G)``: how a per-dimension scale (a standard deviation) transforms."""
        return self.action.abs()

    def key_representation(self, key: str) -> Representation:
        """
        How the group acts on one key of its ``Dict`` observations, as a representation of its own.

        :param key: One of the group's keys
        """
        if self.keys is None or key not in self.keys.slices:
            raise ValueError(f"group '{self.name}' has no observation key {key!r}")
        block = self.keys.slices[key]
        return Representation(self.obs.matrices[:, block, block], self.table, key)

    def action_permutations(self) -> np.ndarray:
        """For ``Discrete``: ``perm[g, a]`` is the action that element g maps action a to."""
        return np.argmax(self.action.matrices, axis=1)

    def transform_obs(self, element: int, obs: np.ndarray | Mapping[str, np.ndarray]) -> Any:
        """
        Apply ``F_g`` to a batch of observations (last axis); for a group of ``Dict`` observations, to each key.

        :param element: Index of the group element
        :param obs: Observations, shape (..., obs_dim), or for ``Dict`` observations arrays by key, each (..., size)
        """
        keys = self.keys
        if not isinstance(obs, Mapping):
            if keys is None:
                return self.obs.apply(element, obs)
            raise ValueError(f"group '{self.name}' acts on Dict observations (keys {', '.join(keys.names)}), not arrays")
        if keys is None:
            raise ValueError(f"group '{self.name}' acts on flat observations, not Dict ones (keys {', '.join(obs)})")
        shapes = {key: np.shape(obs[key]) for key in keys.names}
        moved = keys.unflatten(self.obs.apply(element, keys.flatten(obs)))
        return {key: moved[key].reshape(shapes[key]).astype(np.asarray(obs[key]).dtype, copy=False) for key in shapes}

    def transform_action(self, element: int, action: np.ndarray) -> np.ndarray:
        """
        Apply ``G_g`` to a batch of actions: matrix product for ``Box``, index permutation for ``Discrete``.

        :param element: Index of the group element
        :param action: Actions, shape (..., action_dim) for ``Box``, integer indices for ``Discrete``
        """
        action = np.asarray(action)
        if self.action_type == "discrete":
            return self.action_permutations()[element][action]
        return self.action.apply(element, action)

    def transform_mask(self, element: int, mask: np.ndarray) -> np.ndarray:
        """
        Apply ``P_g`` to a batch of ``Discrete`` action masks: the image mask has at ``P_g a`` what ``mask`` has at
        ``a`` (the mask a mirrored state must have, permuted as the logits are).

        :param element: Index of the group element
        :param mask: Masks, shape (..., n) for ``Discrete(n)``
        """
        if self.action_type != "discrete":
            raise ValueError(f"group '{self.name}' has Box actions, which have no action masks (Discrete actions do)")
        return self.action.apply(element, np.asarray(mask))

    def check_spaces(self, observation_space: spaces.Space, action_space: spaces.Space) -> None:
        """
        Check that this spec fits an environment's spaces; ``ValueError`` with the reason otherwise.

        :param observation_space: Must be a flat ``Box`` of size ``obs_dim`` (a ``Dict`` of the group's keys, each a flat
            ``Box`` of its size, for a group of ``Dict`` observations)
        :param action_space: ``Box`` of size ``action_dim`` whose bounds ``G`` maps onto themselves, or ``Discrete(n)``
        """
        if self.keys is not None:
            self.keys.check_space(observation_space, self.name)
        elif isinstance(observation_space, spaces.Dict):
            raise ValueError(
                f"group '{self.name}' acts on flat observations, but the observation space is a Dict (keys "
                f"{', '.join(observation_space.spaces)}): build the group key by key, GroupSpec({{key: matrices, ...}}, ...)"
            )
        else:
            self._check_flat_obs(observation_space)
        self._check_actions(action_space)

    def _check_flat_obs(self, observation_space: spaces.Space) -> None:
        """``ValueError`` unless the space is a flat ``Box`` of ``obs_dim`` entries."""
        box = check_flat_box(observation_space, f"group '{self.name}'")
        if box.shape[0] != self.obs_dim:
            n, rest = divmod(box.shape[0], self.obs_dim)
            stacked = (
                f"; if the env stacks {n} frames (VecFrameStack({n})), use the group over the stack, "
                f"spec.stacked({n}) (e.g. get_group('{self.name}').stacked({n}))"
                if n > 1 and rest == 0
                else ""
            )
            raise ValueError(
                f"group '{self.name}' acts on {self.obs_dim}-dimensional observations, "
                f"but the observation space has shape {observation_space.shape}{stacked}"
            )

    def _check_actions(self, action_space: spaces.Space) -> None:
        """``ValueError`` unless the group acts on the action space."""
        if self.action_type == "discrete":
            if not isinstance(action_space, spaces.Discrete):
                raise ValueError(f"group '{self.name}' was built for Discrete actions, but the action space is {action_space}")
            if int(action_space.n) != self.action_dim:
                raise ValueError(
                    f"group '{self.name}' permutes {self.action_dim} actions, but the action space is {action_space}"
                )
            return
        if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
            raise ValueError(f"group '{self.name}' was built for flat Box actions, but the action space is {action_space}")
        if action_space.shape[0] != self.action_dim:
            raise ValueError(
                f"group '{self.name}' acts on {self.action_dim}-dimensional actions, but the action space has shape "
                f"{action_space.shape}"
            )
        low, high = action_space.low.astype(np.float64), action_space.high.astype(np.float64)
        for g, m in enumerate(self.action.matrices):
            lo, hi = m @ low, m @ high
            if not (np.allclose(np.minimum(lo, hi), low) and np.allclose(np.maximum(lo, hi), high)):
                raise ValueError(
                    f"group '{self.name}': action matrix of element {g} does not map the action bounds [{low}, {high}] "
                    "onto themselves; equivariant actions would be clipped asymmetrically"
                )

    def __repr__(self) -> str:
        return (
            f"GroupSpec(name={self.name!r}, order={self.order}, obs_dim={self.obs_dim}, "
            f"action_dim={self.action_dim}, action_type={self.action_type!r})"
        )

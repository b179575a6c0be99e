"""Registry of symmetry groups by environment id (numpy only)."""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_equivariant.groups.image import ImageGroupSpec
from sb3_equivariant.groups.maze import MAZE, maze_group, no_maze_group
from sb3_equivariant.groups.minigrid import minigrid_group, no_minigrid_group
from sb3_equivariant.groups.rotation import RotationSpec
from sb3_equivariant.groups.spec import CLOCK_SUFFIX, GroupSpec, rotation_matrix
from sb3_equivariant.groups.symmetry import ActionType, GroupLike, GroupRecord, Symmetry

_REGISTRY: dict[str, Symmetry] = {}
#: Groups derived on first use (from a MuJoCo model, which takes making the env)
_DERIVED: dict[str, Callable[[], GroupSpec]] = {}
#: Groups made from a registered one (``NAME+clock``, ``NAMExN``) so far, by their name (with the group they extend)
_MADE: dict[str, tuple[Symmetry, Symmetry]] = {}
#: MiniGrid mirrors made so far (``None``: the env has none)
_MINIGRID: dict[str, ImageGroupSpec | None] = {}
#: ``NAMExN``: the group ``NAME`` over ``N`` stacked frames (``GroupSpec.stacked``)
_STACKED = re.compile(r"(?P<base>.+)x(?P<n_stack>[1-9][0-9]*)")
#: Maze groups derived from their maps so far (``None``: the map has no symmetry)
_MAZES: dict[str, GroupSpec | None] = {}
#: rl_zoo3's velocity-masked envs, ``NAMENoVel-vN``: the env ``NAME-vN`` with some coordinates zeroed
_NO_VEL = re.compile(r"(?P<name>.+)NoVel(?P<version>-v[0-9]+)")


def _no_vel_base(name: str) -> str | None:
    """The env a velocity-masked env id masks (``CartPoleNoVel-v1``: ``CartPole-v1``), or ``None``."""
    match = _NO_VEL.fullmatch(name)
    return None if match is None else match["name"] + match["version"]


def find_group(name: str) -> Symmetry | None:
    """
    The group registered under a name (derived now if it is derived on first use), or ``None``. A gymnasium-robotics
    maze env id (PointMaze, AntMaze) has the group of its map (``maze_group``), when it has one. Two forms name a
    registered finite group ``NAME`` changed as a wrapper changes its env: ``NAME+clock``, with a gait clock
    (``GaitClock``, mirror groups), and ``NAMExN``, over ``N`` stacked frames (``VecFrameStack``). rl_zoo3's
    velocity-masked env ``NAMENoVel-vN`` has the group of ``NAME-vN``: its mask zeroes coordinates, which leaves the
    group a symmetry as long as it maps masked coordinates to masked ones (``check_symmetry`` checks it). A MiniGrid
    env of the ``minigrid`` package has the mirror of its view (``minigrid_group``) unless its dynamics lack it.

    :param name: Registry name (usually a Gymnasium env id)
    """
    if name in _DERIVED:
        _REGISTRY[name] = _DERIVED.pop(name)()
    if name in _REGISTRY:
        return _REGISTRY[name]
    stacked = _STACKED.fullmatch(name)
    if name.endswith(CLOCK_SUFFIX):
        return _made(name, name[: -len(CLOCK_SUFFIX)], _with_clock)
    if stacked is not None:
        n_stack = int(stacked["n_stack"])
        return _made(name, stacked["base"], lambda base: base.stacked(n_stack))
    if MAZE.fullmatch(name) is not None:
        return _maze(name)
    if name.startswith("MiniGrid-"):
        if name not in _MINIGRID:
            _MINIGRID[name] = minigrid_group(name)
        return _MINIGRID[name]
    base_name = _no_vel_base(name)
    return None if base_name is None else find_group(base_name)


def _maze(name: str) -> GroupSpec | None:
    """A maze env's group, derived from its map once (``None``: the map has none, or no gymnasium-robotics)."""
    if name not in _MAZES:
        _MAZES[name] = maze_group(name)
    return _MAZES[name]


def _with_clock(base: GroupSpec | ImageGroupSpec) -> GroupSpec | None:
    if not isinstance(base, GroupSpec) or base.rotation_generator is not None or base.order > 2:
        return None
    return base.with_clock()


def _made(name: str, base_name: str, make: Callable[[Any], Symmetry | None]) -> Symmetry | None:
    """A group made from the registered finite group ``base_name`` (kept while that stays the same group)."""
    base = find_group(base_name)
    if not isinstance(base, (GroupSpec, ImageGroupSpec)):
        return None
    cached = _MADE.get(name)
    if cached is None or cached[0] is not base:
        made = make(base)
        if made is None:
            return None
        cached = _MADE[name] = (base, made)
    return cached[1]


def env_group_name(env: gym.Env | str | None) -> str | None:
    """
    The registry name of an env's group: what a wrapper declares as ``symmetry_group_name`` (``GaitClock``: the
    group of the env it wraps, with its clock), else the env id; ``None`` when neither is known.

    :param env: The env, wrapped or not, or its id
    """
    if env is None or isinstance(env, str):
        return env
    try:
        return env.get_wrapper_attr("symmetry_group_name")
    except AttributeError:
        return None if env.spec is None else env.spec.id


def register_group(env_id: str, spec: Symmetry, overwrite: bool = False) -> None:
    """
    Register a group under an environment id (or any name), so that ``get_group`` and ``policy_kwargs`` find it.

    :param env_id: Registry name, usually the Gymnasium id (``"CartPole-v1"``); ``"Env-v0/C4"`` style names
        select one of several groups of an env
    :param spec: The group: a ``GroupSpec`` or a ``RotationSpec``
    :param overwrite: Replace an existing entry instead of raising
    """
    if not isinstance(env_id, str) or not env_id:
        raise TypeError(f"register_group needs a non-empty string as the name, got {env_id!r}")
    if not isinstance(spec, Symmetry):
        raise TypeError(f"register_group needs a GroupSpec or a RotationSpec, got {type(spec).__name__}")
    if (env_id in _REGISTRY or env_id in _DERIVED) and not overwrite:
        raise ValueError(f"a group is already registered as '{env_id}'; pass overwrite=True to replace it")
    _DERIVED.pop(env_id, None)
    _REGISTRY[env_id] = spec


def list_groups() -> list[str]:
    """Names of all registered groups, sorted (the forms ``NAME+clock`` and ``NAMExN`` aside: see ``find_group``)."""
    return sorted({*_REGISTRY, *_DERIVED})


def get_group(env_id: str) -> Symmetry:
    """
    The group registered under a name; ``KeyError`` (listing the registered names) if there is none.

    :param env_id: Registry name (usually a Gymnasium env id)
    """
    spec = find_group(env_id)
    reason = no_maze_group(env_id) or no_minigrid_group(env_id)
    if spec is None and reason is not None:
        raise KeyError(f"no symmetry group for '{env_id}': {reason}")
    if spec is None:
        raise KeyError(
            f"no symmetry group is registered for '{env_id}'. Registered: {', '.join(list_groups())} (and the mirror "
            f"groups with a gait clock, as NAME{CLOCK_SUFFIX}, and any finite group over N stacked frames, as NAMExN). "
            "Define one with GroupSpec(...) or GroupSpec.from_generators(...), then either "
            f"register_group('{env_id}', spec) or pass policy_kwargs=dict(group=spec)"
        )
    return spec


def _from_record(record: GroupRecord) -> Symmetry:
    """
    The group of a record: the registered group of its name when that has the same matrices (with everything else it
    carries, such as its simulator matrices), and otherwise the recorded group, with a warning when its name now
    stands for another group (a model stays exact to the group it was trained with).
    """
    kinds: dict[str, Callable[[GroupRecord], Symmetry]] = {
        "rotation": RotationSpec.from_record,
        "image": ImageGroupSpec.from_record,
    }
    recorded = kinds.get(record.get("kind", ""), GroupSpec.from_record)(record)
    registered = find_group(recorded.name)
    if registered is not None and registered.same_matrices(recorded):
        return registered
    if registered is not None:
        warnings.warn(
            f"the group '{recorded.name}' recorded in this model differs from the group registered as "
            f"'{recorded.name}' now; using the recorded one, so the model stays exactly as trained",
            stacklevel=3,
        )
    return recorded


FIX = "Pass group=... (a registry name or a GroupSpec)"


def resolve_group(
    group: GroupLike | None = None,
    env: gym.Env | str | None = None,
    *,
    who: str = "resolve_group",
    fix: str = FIX,
    rotations: bool = True,
) -> Symmetry:
    """
    The one lookup of the group a component works with: ``group`` if given (a registry name, a group, or the record
    a model file keeps, see ``_from_record``), else the group registered for the env (its wrappers' group name, see
    ``env_group_name``, or its id).

    :param group: Registry name, group or record (``None``: the env's)
    :param env: The env (wrapped or not) or its registry name, to fall back on
    :param who: The component, for messages
    :param fix: How the component takes a group, for messages
    :param rotations: Whether the component works with continuous rotation groups (``RotationSpec``); if not, one
        is refused with a ``ValueError``
    :raises KeyError: for a registry name nothing is registered under
    :raises ValueError: when neither a group nor an env's registered group is found
    """
    spec = _resolve(group, env, who, fix)
    if isinstance(spec, RotationSpec) and not rotations:
        raise ValueError(
            f"{who} works with finite groups, and '{spec.name}' is the continuous rotation group {spec.group_name}: "
            "use a finite subgroup (for Reacher, 'Reacher-v5/C4' or '/C8'), or EquivMlpPolicy, which is exact to it"
        )
    return spec


def _resolve(group: GroupLike | None, env: gym.Env | str | None, who: str, fix: str) -> Symmetry:
    if isinstance(group, Symmetry):
        return group
    if isinstance(group, str):
        return get_group(group)
    if isinstance(group, dict):
        return _from_record(group)
    if group is not None:
        raise TypeError(f"group must be a registry name, a GroupSpec or a group record, got {type(group).__name__}")
    name = env_group_name(env)
    if name is None:
        raise ValueError(f"{who} needs a symmetry group and cannot tell the env id. {fix}")
    spec = find_group(name)
    base_name = _no_vel_base(name)
    if spec is None and base_name is not None:
        raise ValueError(
            f"{who} needs a symmetry group, and '{name}' masks the velocities of '{base_name}', for which no group is "
            f"registered. {fix}, or register one for the base env with register_group('{base_name}', spec)"
        )
    reason = (no_maze_group(name) or no_minigrid_group(name)) if spec is None else None
    if reason is not None:
        raise ValueError(f"{who} needs a symmetry group, and {reason}. {fix}")
    if spec is None:
        raise ValueError(
            f"{who} needs a symmetry group, and no group is registered for '{name}'. Registered: "
            f"{', '.join(list_groups())}. {fix}, or register one with register_group('{name}', spec)"
        )
    return spec


def _mirror(dim: int, flipped: list[int], swapped: Sequence[tuple[int, int]] = ()) -> np.ndarray:
    """The reflection that negates the ``flipped`` coordinates and exchanges each ``swapped`` pair."""
    m = np.eye(dim)
    for i in flipped:
        m[i, i] = -1.0
    for i, j in swapped:
        m[[i, j]] = m[[j, i]]
    return m


def _reflection(
    name: str,
    obs: np.ndarray,
    action: np.ndarray,
    action_type: ActionType,
    state: np.ndarray | None = None,
    simulator: str | None = None,
    unchecked_reason: str | None = None,
) -> GroupSpec:
    """A two-element group: the identity and one reflection."""
    return GroupSpec(
        [np.eye(len(obs)), obs],
        [np.eye(len(action)), action],
        action_type=action_type,
        name=name,
        state_matrices=None if state is None else [np.eye(len(state)), state],
        simulator=simulator,
        unchecked_reason=unchecked_reason,
    )


def _plane_rotation_generator(dim: int, pairs: list[tuple[int, int]]) -> np.ndarray:
    """The skew-symmetric generator that turns each ``(x, y)`` pair of coordinates counter-clockwise."""
    a = np.zeros((dim, dim))
    for x, y in pairs:
        a[x, y], a[y, x] = -1.0, 1.0
    return a


def reacher_group(order: int, version: str = "v5") -> GroupSpec:
    """
    Reacher's rotations by multiples of ``2 pi / order`` about the arena's centre (C_N, a subgroup of SO(2)): they
    turn the shoulder angle (``cos q0, sin q0``), the target position and the fingertip-target vector; the elbow, the
    joint velocities and the torques are unchanged.

    :param order: N, the number of rotations
    :param version: ``"v5"`` (10-dim observations) or ``"v4"`` (11: the fingertip-target vector has a z entry)
    """
    # observation: cos q0, cos q1, sin q0, sin q1, target x, y, q0_dot, q1_dot, fingertip - target (x, y[, z])
    obs_dim = {"v4": 11, "v5": 10}[version]
    generator = _plane_rotation_generator(obs_dim, [(0, 2), (4, 5), (8, 9)])
    # simulator state: (cos q0, sin q0), q1, target x, y, then the velocities of q0, q1, target x, y
    state_generator = _plane_rotation_generator(9, [(0, 1), (3, 4), (7, 8)])
    angle = 2 * np.pi / order
    return GroupSpec.from_generators(
        [rotation_matrix(generator, angle)],
        [np.eye(2)],
        action_type="box",
        name=f"Reacher-{version}/C{order}",
        state_generators=[rotation_matrix(state_generator, angle)],
        simulator="mujoco",
        state_angles=(0,),
        rotation_generator=generator,
    )


def reacher_rotations(version: str = "v5", reflection: bool = False) -> RotationSpec:
    """
    Reacher's continuous rotations about the arena's centre, SO(2) (with ``reflection``: O(2), adding the mirror
    across the shoulder's direction, which negates both joints, their torques and the y entries). The frame is the
    shoulder angle ``(cos q0, sin q0)``, defined in every state.

    :param version: ``"v5"`` (10-dim observations) or ``"v4"`` (11: the fingertip-target vector has a z entry)
    :param reflection: O(2) instead of SO(2)
    """
    # observation: cos q0, cos q1, sin q0, sin q1, target x, y, q0_dot, q1_dot, fingertip - target (x, y[, z])
    obs_dim = {"v4": 11, "v5": 10}[version]
    # simulator state: (cos q0, sin q0), q1, target x, y, then the velocities of q0, q1, target x, y
    mirror_obs = _mirror(obs_dim, [2, 3, 5, 6, 7, 9]) if reflection else None
    mirror_action = -np.eye(2) if reflection else None
    mirror_state = _mirror(9, [1, 2, 4, 5, 6, 8]) if reflection else None
    return RotationSpec(
        obs_dim,
        2,
        frame=(0, 2),
        obs_angles=[(0, 2)],
        obs_vectors=[(4, 5), (8, 9)],
        name=f"Reacher-{version}/{'O2' if reflection else 'SO2'}",
        simulator="mujoco",
        state_dim=9,
        state_angles=(0,),
        state_pairs=[(0, 1), (3, 4), (7, 8)],
        reflection_obs=mirror_obs,
        reflection_action=mirror_action,
        reflection_state=mirror_state,
    )


_LUNAR_LANDER_UNCHECKED = (
    "LunarLander has no simulator state to set and mirror: its lander and legs are Box2D bodies in contact with a "
    "terrain drawn at random per episode (a mirrored state would need the mirrored terrain), and its engines add "
    "random dispersion at every step, so the reflection holds in distribution and cannot be tested step by step"
)


def _register_builtins() -> None:
    # CartPole's simulator state is its observation: (x, x_dot, theta, theta_dot); the pushes left and right swap
    swap = _mirror(2, [], [(0, 1)])
    register_group("CartPole-v1", _reflection("CartPole-v1", -np.eye(4), swap, "discrete", -np.eye(4), "classic"))
    for version in ("v4", "v5"):
        # qpos = (slider, hinge), qvel = their velocities; the observation is (qpos, qvel)
        name = f"InvertedPendulum-{version}"
        register_group(name, _reflection(name, -np.eye(4), -np.eye(1), "box", -np.eye(4), "mujoco"))
    for version in ("v4", "v5"):
        for order in (2, 4, 8):
            register_group(f"Reacher-{version}/C{order}", reacher_group(order, version))
        register_group(f"Reacher-{version}", get_group(f"Reacher-{version}/C4"))
        register_group(f"Reacher-{version}/SO2", reacher_rotations(version))
        register_group(f"Reacher-{version}/O2", reacher_rotations(version, reflection=True))
    # Pendulum: obs (cos q, sin q, q_dot), state (q, q_dot), torque
    register_group("Pendulum-v1", _reflection("Pendulum-v1", _mirror(3, [1, 2]), -np.eye(1), "box", -np.eye(2), "classic"))
    # Acrobot: obs (cos q1, sin q1, cos q2, sin q2, q1_dot, q2_dot), state (q1, q2, q1_dot, q2_dot);
    # actions are torques -1, 0, +1
    register_group(
        "Acrobot-v1",
        _reflection("Acrobot-v1", _mirror(6, [1, 3, 4, 5]), _mirror(3, [], [(0, 2)]), "discrete", -np.eye(4), "classic"),
    )
    # InvertedDoublePendulum: obs (x, sin q1, sin q2, cos q1, cos q2, velocities (3), constraint forces (v4: 3, v5: 1))
    for version, obs_dim in (("v4", 11), ("v5", 9)):
        name = f"InvertedDoublePendulum-{version}"
        obs = _mirror(obs_dim, [0, 1, 2, *range(5, obs_dim)])
        register_group(name, _reflection(name, obs, -np.eye(1), "box", -np.eye(6), "mujoco"))
    # LunarLander: obs (x, y, x_dot, y_dot, angle, angle_dot, left leg, right leg). Discrete actions: noop, left
    # orientation engine, main engine, right orientation engine. Box actions: main throttle, lateral (left below
    # -0.5, right above 0.5)
    lander = _mirror(8, [0, 2, 4, 5], [(6, 7)])
    landers: tuple[tuple[str, np.ndarray, ActionType], ...] = (
        ("LunarLander-v3", _mirror(4, [], [(1, 3)]), "discrete"),
        ("LunarLanderContinuous-v3", _mirror(2, [1]), "box"),
    )
    for name, action, action_type in landers:
        register_group(name, _reflection(name, lander, action, action_type, unchecked_reason=_LUNAR_LANDER_UNCHECKED))


#: The mirrors of the MuJoCo walkers, derived from their models: Walker2d's legs swap in their plane; Swimmer, Ant and
#: the humanoids are reflected through the vertical plane of the direction of travel (y -> -y)
WALKER_MIRRORS = {
    "Walker2d-v5": (1, 1, 1),
    "Swimmer-v5": (1, -1, 1),
    "Ant-v5": (1, -1, 1),
    "Humanoid-v5": (1, -1, 1),
    "HumanoidStandup-v5": (1, -1, 1),
}


def _derived_mirror(env_id: str, reflection: tuple[int, int, int]) -> Callable[[], GroupSpec]:
    def derive() -> GroupSpec:
        from sb3_equivariant.groups.mujoco_mirror import mirror_group

        return mirror_group(env_id, reflection)

    return derive


_register_builtins()
for _env_id, _reflection_signs in WALKER_MIRRORS.items():
    _DERIVED[_env_id] = _derived_mirror(_env_id, _reflection_signs)

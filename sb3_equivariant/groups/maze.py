"""
The symmetry groups of gymnasium-robotics' PointMaze and AntMaze tasks, derived from each maze's map (numpy and
gymnasium only; gymnasium-robotics, the ``robotics`` extra, registers the envs and their maps).

A maze is symmetric under a reflection or rotation of the plane that maps its map onto itself: every cell to a cell of
the same kind (wall, free, goal ``g``, reset ``r``, either ``c``), about the maze's centre, which is the origin of the
simulation. Then goals and resets are drawn from a mirrored set with mirrored noise (uniform in a square), the
distance to the goal is unchanged, and the point's dynamics (a ball pushed by a force along x and y) are mirrored too.
The group acts alike on every planar quantity: the position, the velocity, both goals and the force. UMaze has one
mirror (y -> -y), Open and Open_Diverse_GR the two mirrors of a rectangle; Medium, Large and the ``_Diverse_G`` mazes
(one reset cell in a corner) have none.

In an AntMaze the map's mirrors come with the Ant's own (``mirror_group`` of ``Ant-v5``, derived from its model):
the mirror x -> -x or y -> -y of the body, its joints, actuators and contact forces. The maze's ``observation`` is
Ant-v5's observation (its position is the ``achieved_goal``), and its simulator state the Ant's with the goal after it.
A map symmetry that exchanges x and y (a square map's) would need a quarter turn of the Ant, which a mirror is not:
AntMaze groups keep the map's mirrors and half turn only. AntMaze v5 only (its Ant is Ant-v5).
"""

from __future__ import annotations

import contextlib
import io
import re
from collections.abc import Sequence

import gymnasium as gym
import numpy as np

from sb3_equivariant.groups.spec import GroupSpec

#: A maze env id (``PointMaze_UMaze-v3``, ``PointMaze_OpenDense-v3``, ``AntMaze_UMaze-v5``, ...)
MAZE = re.compile(r"(?P<agent>Point|Ant)Maze_(?P<maze>.+?)(?P<dense>Dense)?-v(?P<version>[0-9]+)")
_TURN, _MIRROR = np.array([[0.0, -1.0], [1.0, 0.0]]), np.diag([1.0, -1.0])
#: The symmetries of the square as matrices of the plane, the identity first: rotations by 0, 90, 180 and 270
#: degrees, then the same followed by the mirror y -> -y
PLANE_SYMMETRIES = [np.linalg.matrix_power(_TURN, k) @ m + 0.0 for m in (np.eye(2), _MIRROR) for k in range(4)]  # no -0.0


def _cells(maze_map: Sequence[Sequence[object]]) -> np.ndarray:
    """The map as an array of cell kinds (strings: ``1`` wall, ``0`` free, ``g``, ``r``, ``c``)."""
    rows = [[str(cell) for cell in row] for row in maze_map]
    if not rows or len({len(row) for row in rows}) != 1:
        raise ValueError("a maze map is a non-empty list of rows of equal length")
    return np.array(rows)


def _moved_cell(matrix: np.ndarray, i: int, j: int, shape: tuple[int, int]) -> tuple[int, int] | None:
    """Where a plane symmetry takes cell ``(i, j)`` (row from the top, column from the left), ``None`` off the map."""
    length, width = shape
    centre = np.array([j + 0.5 - width / 2, length / 2 - i - 0.5])  # the cell's centre, in cells, about the middle
    x, y = matrix @ centre
    i2, j2 = length / 2 - 0.5 - y, x - 0.5 + width / 2
    if not (np.isclose(i2, round(i2)) and np.isclose(j2, round(j2))):
        return None
    i2, j2 = round(i2), round(j2)
    return (i2, j2) if 0 <= i2 < length and 0 <= j2 < width else None


def map_symmetries(maze_map: Sequence[Sequence[object]]) -> list[np.ndarray]:
    """
    The plane symmetries (among ``PLANE_SYMMETRIES``) that map a maze's map onto itself, cell kinds kept; the identity
    first. They form a group.

    :param maze_map: The map, rows from the top (gymnasium-robotics' ``maze_map``)
    """
    cells = _cells(maze_map)
    found = []
    for matrix in PLANE_SYMMETRIES:
        moved = [(_moved_cell(matrix, i, j, cells.shape), cells[i, j]) for i, j in np.ndindex(cells.shape)]
        if all(cell is not None and cells[cell] == kind for cell, kind in moved):
            found.append(matrix)
    return found


def maze_group(env_id: str) -> GroupSpec | None:
    """
    The group of a PointMaze or AntMaze env, derived from its map (with the Ant's mirrors for an AntMaze), or ``None``
    when the map has no symmetry but the identity (or the id is not a registered maze env).

    :param env_id: A maze env id (gymnasium-robotics registered)
    """
    match, spec = MAZE.fullmatch(env_id), _env_spec(env_id)
    if spec is None or match is None:
        return None
    elements = _usable(match["agent"], map_symmetries(spec.kwargs["maze_map"]))
    if len(elements) == 1 or (match["agent"] == "Ant" and match["version"] != "5"):
        return None
    if match["agent"] == "Ant":
        return _ant_maze_group(env_id, elements)
    return GroupSpec(
        {
            "observation": [np.kron(np.eye(2), m) for m in elements],  # position and velocity
            "achieved_goal": elements,
            "desired_goal": elements,
        },
        elements,  # the force along x and y
        name=env_id,
        state_matrices=[np.kron(np.eye(3), m) for m in elements],  # qpos, qvel and the goal
        simulator="maze",
    )


def _usable(agent: str, elements: list[np.ndarray]) -> list[np.ndarray]:
    """The map symmetries the agent follows: all for the point, the mirrors and half turn (diagonal ones) for the Ant."""
    return elements if agent == "Point" else [m for m in elements if np.count_nonzero(m) == 2 and m[0, 1] == 0]


def _ant_maze_group(env_id: str, elements: list[np.ndarray]) -> GroupSpec:
    """An AntMaze group: each map symmetry ``diag(sx, sy)`` with the Ant's mirrors x -> -x (``sx < 0``), y -> -y."""
    from sb3_equivariant.groups.mujoco_mirror import mirror_group

    mirrors = [mirror_group("Ant-v5", reflection) for reflection in ((-1, 1, 1), (1, -1, 1))]

    def ant(m: np.ndarray, part: str) -> np.ndarray:
        matrices = [getattr(g, part).matrices for g in mirrors]
        result = np.eye(matrices[0].shape[1])
        for axis in range(2):
            result = result @ matrices[axis][1 if m[axis, axis] < 0 else 0]
        return result

    return GroupSpec(
        {"observation": [ant(m, "obs") for m in elements], "achieved_goal": elements, "desired_goal": elements},
        [ant(m, "action") for m in elements],
        name=env_id,
        state_matrices=[_block_diagonal(ant(m, "state"), m) for m in elements],
        simulator="maze",
    )


def _block_diagonal(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    out = np.zeros((len(first) + len(second),) * 2)
    out[: len(first), : len(first)], out[len(first) :, len(first) :] = first, second
    return out


def no_maze_group(env_id: str) -> str | None:
    """
    Why a maze env id has no group (its map has no symmetry its agent follows, an AntMaze before v5, or
    gymnasium-robotics is not installed); ``None`` for any other id and for one that has a group.

    :param env_id: An env id
    """
    match = MAZE.fullmatch(env_id)
    if match is None:
        return None
    spec = _env_spec(env_id)
    if spec is None:
        return f"'{env_id}' is a gymnasium-robotics env: install it with pip install \"sb3-equivariant[robotics]\""
    if match["agent"] == "Ant" and match["version"] != "5":
        return f"'{env_id}': AntMaze groups are for v5, whose Ant is Ant-v5 (use AntMaze_{match['maze']}-v5)"
    if len(_usable(match["agent"], map_symmetries(spec.kwargs["maze_map"]))) == 1:
        return (
            f"the map of '{env_id}' has no reflection or rotation that maps its free, goal and reset cells onto cells of "
            "the same kind, so the maze has no symmetry for a group to express"
        )
    return None


def _env_spec(env_id: str) -> gym.envs.registration.EnvSpec | None:
    """The env's registration, with gymnasium-robotics imported (``None`` without it, or for an unknown id)."""
    try:
        with contextlib.redirect_stderr(io.StringIO()):  # the notice gymnasium-robotics 1.4 prints at its import
            import gymnasium_robotics  # noqa: F401  (registers the envs)
    except ImportError:
        return None
    try:
        spec = gym.spec(env_id)
    except gym.error.Error:
        return None
    return spec if "maze_map" in (spec.kwargs or {}) else None

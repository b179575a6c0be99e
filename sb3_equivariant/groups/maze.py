"""
The symmetry groups of gymnasium-robotics' PointMaze tasks, derived from each maze's map (numpy and gymnasium only;
gymnasium-robotics, the ``robotics`` extra, registers the envs and their maps).

A maze is symmetric under a reflection or rotation of the plane that maps its map onto itself: every cell to a cell of
the same kind (wall, free, goal ``g``, reset ``r``, either ``c``), about the maze's centre, which is the origin of the
simulation. Then goals and resets are drawn from a mirrored set with mirrored noise (uniform in a square), the
distance to the goal is unchanged, and the point's dynamics (a ball pushed by a force along x and y) are mirrored too.
The group acts alike on every planar quantity: the position, the velocity, both goals and the force. UMaze has one
mirror (y -> -y), Open and Open_Diverse_GR the two mirrors of a rectangle; Medium, Large and the ``_Diverse_G`` mazes
(one reset cell in a corner) have none.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import gymnasium as gym
import numpy as np

from sb3_equivariant.groups.spec import GroupSpec

#: A PointMaze env id (``PointMaze_UMaze-v3``, ``PointMaze_OpenDense-v3``, ...)
POINT_MAZE = re.compile(r"PointMaze_(?P<maze>.+?)(?P<dense>Dense)?-v(?P<version>[0-9]+)")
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


def point_maze_group(env_id: str) -> GroupSpec | None:
    """
    The group of a PointMaze env, derived from its map, or ``None`` when the map has no symmetry but the identity (or
    the id is not a registered PointMaze env).

    :param env_id: A PointMaze env id (gymnasium-robotics registered)
    """
    spec = _env_spec(env_id)
    if spec is None or POINT_MAZE.fullmatch(env_id) is None:
        return None
    elements = map_symmetries(spec.kwargs["maze_map"])
    if len(elements) == 1:
        return None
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


def no_point_maze_group(env_id: str) -> str | None:
    """
    Why a PointMaze env id has no group (its map has no symmetry, or gymnasium-robotics is not installed); ``None``
    for any other id and for one that has a group.

    :param env_id: An env id
    """
    if POINT_MAZE.fullmatch(env_id) is None:
        return None
    spec = _env_spec(env_id)
    if spec is None:
        return f"'{env_id}' is a gymnasium-robotics env: install it with pip install \"sb3-equivariant[robotics]\""
    if len(map_symmetries(spec.kwargs["maze_map"])) == 1:
        return (
            f"the map of '{env_id}' has no reflection or rotation that maps its free, goal and reset cells onto cells of "
            "the same kind, so the maze has no symmetry for a group to express"
        )
    return None


def _env_spec(env_id: str) -> gym.envs.registration.EnvSpec | None:
    """The env's registration, with gymnasium-robotics imported (``None`` without it, or for an unknown id)."""
    try:
        import gymnasium_robotics  # noqa: F401  (registers the envs)
    except ImportError:
        return None
    try:
        spec = gym.spec(env_id)
    except gym.error.Error:
        return None
    return spec if "maze_map" in (spec.kwargs or {}) else None

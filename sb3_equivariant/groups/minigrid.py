"""
MiniGrid's mirror: the left-right mirror of the agent's egocentric view with turn-left and turn-right exchanged, the
group of every env of the ``minigrid`` package whose dynamics it is a symmetry of (numpy only).

The view's first axis is the agent's left-right (MiniGrid encodes grids as ``[x, y]``, and the agent looks along
-y from the middle of the bottom row), so the mirror flips axis 0 of the (7, 7, 3) image that ``ImgObsWrapper`` gives.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from sb3_equivariant.groups.image import ImageGroupSpec

#: MiniGrid's actions: left, right, forward, pickup, drop, toggle, done
MINIGRID_ACTIONS = 7
#: The simulator name of MiniGrid worlds (``ImageGroupSpec.simulator``)
MINIGRID = "minigrid"


def minigrid_mirror(name: str = "minigrid-mirror", channels: int = 3, n_actions: int = MINIGRID_ACTIONS) -> ImageGroupSpec:
    """
    The left-right mirror of MiniGrid's egocentric view (axis 0 of the image flipped, channels unchanged) with
    turn-left and turn-right exchanged: a group of order 2.

    :param name: Name of the group
    :param channels: Channels of the view (3: object, colour, state)
    :param n_actions: The env's actions (7; Dynamic-Obstacles has only left, right and forward)
    """
    actions = np.eye(n_actions)[[1, 0, *range(2, n_actions)]]
    return ImageGroupSpec.from_generators(
        [np.diag([-1.0, 1.0])], [np.eye(channels)], [actions], "discrete", name, simulator=MINIGRID
    )


#: MiniGrid envs the mirror is not registered for, by a part of their id, and why
NOT_MIRRORED = {
    "Dynamic-Obstacles": "its obstacles move at random each step, so a mirrored world does not follow the mirrored "
    "trajectory step by step (the mirror holds only in distribution, which check_symmetry cannot test)",
    "WFC": "its maps are generated from pattern images that minigrid 3.3.0's wheel does not ship, so the env cannot be "
    "made and the mirror was not checked",
}


def minigrid_group(env_id: str) -> ImageGroupSpec | None:
    """
    The mirror of a MiniGrid env (one of the ``minigrid`` package's, as ``check_symmetry`` verified it on every one),
    named by its id; ``None`` for another id and for the envs of ``NOT_MIRRORED``.

    :param env_id: An env id
    """
    if no_minigrid_group(env_id) is not None or not _is_minigrid(env_id):
        return None
    return minigrid_mirror(env_id)


def no_minigrid_group(env_id: str) -> str | None:
    """Why a MiniGrid env of the ``minigrid`` package has no group (``None`` for any other id, or one that has)."""
    if not _is_minigrid(env_id):
        return None
    for part, reason in NOT_MIRRORED.items():
        if part in env_id:
            return f"'{env_id}' has no mirror group: {reason}"
    return None


def _is_minigrid(env_id: str) -> bool:
    """
    Whether the env id is one the ``minigrid`` package registers (its registration names a ``minigrid`` class), with
    the package imported (``False`` without it).
    """
    try:
        import minigrid  # noqa: F401  (registers the envs)
    except ImportError:
        return False
    spec = gym.registry.get(env_id)
    entry = getattr(spec, "entry_point", None)
    return isinstance(entry, str) and entry.startswith("minigrid.")

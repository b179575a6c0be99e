"""
``MirrorMaze-v0``: a small grid maze, mirror-symmetric about its middle column, whose moves into walls are masked
(``action_masks()``, as sb3-contrib's MaskablePPO reads it), with its mirror group registered under its id (numpy and
gymnasium only, on ``sb3_equivariant.groups``). Importing ``sb3_equivariant`` registers both, so rl_zoo3 finds the env with
``--gym-packages sb3_equivariant``.

The agent starts at the bottom of the middle column; one of the two top corners, drawn per episode, is the goal.
Observation: the agent's cell one-hot (row-major, ``WIDTH * HEIGHT`` entries), then the goal one-hot (left, right).
Actions: up, down, left, right. Reward: ``+1`` on reaching the goal (which ends the episode), ``STEP_COST`` below
zero for every other step; an episode is cut at ``MAX_STEPS``. The shortest path to either goal has 17 steps (return
0.84), and a uniformly random valid move seldom reaches the goal within ``MAX_STEPS``; a mean
return of 0.8, the YAML's threshold, is reaching the goal every time in 21 steps on average.

The mirror exchanges the columns ``x`` and ``WIDTH - 1 - x``, the two goals, and the moves left and right; the walls
are mirror-symmetric, so the mask of a mirrored state is the mirrored mask. The simulator state is ``(x - CENTRE, y,
goal)`` with ``goal`` -1 (left) or +1 (right), which the mirror negates in its first and last entries
(``check_symmetry`` steps the maze from sampled states and their mirror images).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_equivariant.groups import GroupSpec, find_group, register_group

#: The maze, top row first: ``#`` wall, ``G`` a goal corner, ``S`` the start
LAYOUT = (
    "G.#.....#.G",
    ".##.###.##.",
    "....#.#....",
    "###.#.#.###",
    "....#.#....",
    ".####.####.",
    ".....S.....",
)
HEIGHT, WIDTH = len(LAYOUT), len(LAYOUT[0])
CENTRE = WIDTH // 2
#: (dx, dy) of the actions up, down, left, right
MOVES = ((0, 1), (0, -1), (-1, 0), (1, 0))
STEP_COST = 0.01
MAX_STEPS = 100
ENV_ID = "MirrorMaze-v0"
CELL_PIXELS = 16


def _wall(x: int, y: int) -> bool:
    """Whether cell ``(x, y)`` (``y = 0`` the bottom row) is a wall or off the grid."""
    return not (0 <= x < WIDTH and 0 <= y < HEIGHT) or LAYOUT[HEIGHT - 1 - y][x] == "#"


class MirrorMaze(gym.Env):
    """
    The maze of the module docstring. ``state`` is the simulator state ``(x - CENTRE, y, goal)`` (floats: a set
    state is rounded to the nearest cell).

    :param render_mode: ``None`` or ``"rgb_array"`` (``render()`` draws the maze, ``CELL_PIXELS`` per cell)
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"]}  # noqa: RUF012  (gymnasium's class attribute)

    def __init__(self, render_mode: str | None = None) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"{ENV_ID} renders as render_mode='rgb_array' (or None), not {render_mode!r}")
        self.render_mode = render_mode
        self.observation_space = spaces.Box(0.0, 1.0, shape=(WIDTH * HEIGHT + 2,), dtype=np.float32)
        self.action_space = spaces.Discrete(len(MOVES))
        self.state: np.ndarray = np.array([0.0, 0.0, -1.0])

    def _cell(self) -> tuple[int, int, int]:
        """The agent's column, row and the goal (-1 left, +1 right)."""
        x, y, goal = np.rint(self.state).astype(int)
        return int(x) + CENTRE, int(y), 1 if goal > 0 else -1

    def _get_obs(self) -> np.ndarray:
        x, y, goal = self._cell()
        obs = np.zeros(WIDTH * HEIGHT + 2, dtype=np.float32)
        obs[y * WIDTH + x] = 1.0
        obs[WIDTH * HEIGHT + (goal > 0)] = 1.0
        return obs

    def render(self) -> np.ndarray:
        """The maze as an RGB image: walls black, free cells white, the goal green, the agent red."""
        x, y, goal = self._cell()
        image = np.array([[[0, 0, 0] if c == "#" else [255, 255, 255] for c in row] for row in LAYOUT], dtype=np.uint8)
        image[0, WIDTH - 1 if goal > 0 else 0] = (0, 160, 0)
        image[HEIGHT - 1 - y, x] = (220, 0, 0)
        return image.repeat(CELL_PIXELS, axis=0).repeat(CELL_PIXELS, axis=1)

    def action_masks(self) -> np.ndarray:
        """Which moves stay inside the maze (``False``: into a wall or off the grid)."""
        x, y, _ = self._cell()
        return np.array([not _wall(x + dx, y + dy) for dx, dy in MOVES])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        goal = 1.0 if self.np_random.random() < 0.5 else -1.0
        self.state = np.array([0.0, 0.0, goal])
        return self._get_obs(), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        x, y, goal = self._cell()
        dx, dy = MOVES[int(action)]
        if not _wall(x + dx, y + dy):  # a masked move leaves the agent where it is
            x, y = x + dx, y + dy
        self.state = np.array([float(x - CENTRE), float(y), float(goal)])
        reached = y == HEIGHT - 1 and x == (WIDTH - 1 if goal > 0 else 0)
        return self._get_obs(), 1.0 if reached else -STEP_COST, reached, False, {}


def mirror_group() -> GroupSpec:
    """The maze's mirror: the cells' columns and the two goals exchanged, the moves left and right swapped."""
    cells = np.arange(WIDTH * HEIGHT)
    mirrored = (cells // WIDTH) * WIDTH + (WIDTH - 1 - cells % WIDTH)
    order = np.concatenate([mirrored, [WIDTH * HEIGHT + 1, WIDTH * HEIGHT]])
    obs, action, state = np.eye(len(order))[order], np.eye(len(MOVES))[[0, 1, 3, 2]], np.diag([-1.0, 1.0, -1.0])
    return GroupSpec(
        [np.eye(len(obs)), obs],
        [np.eye(len(action)), action],
        action_type="discrete",
        name=ENV_ID,
        state_matrices=[np.eye(3), state],
        simulator="classic",
    )


def register() -> None:
    """Register the env with gymnasium and its group under the same id (once each)."""
    if ENV_ID not in gym.registry:
        gym.register(ENV_ID, entry_point=f"{__name__}:MirrorMaze", max_episode_steps=MAX_STEPS)
    if find_group(ENV_ID) is None:
        register_group(ENV_ID, mirror_group())

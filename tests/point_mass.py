"""
A planar point mass pushed by a force towards a goal: every quantity of it is a 2-vector (position, velocity, goal,
force), so the rotations about the origin are a symmetry that turns the actions too. The force is limited by its norm
(a thrust limit, which commutes with rotations), and the state is ``env.state`` (what ``check_symmetry``'s
``"classic"`` simulator reads and sets).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_equivariant.groups import RotationSpec

#: observation: position x, y, velocity x, y, goal x, y; the goal is the frame (it never reaches the origin)
PAIRS = [(0, 1), (2, 3), (4, 5)]
MIRROR = np.diag([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])


class PointMass(gym.Env):
    """A point mass in the plane, pushed by a force of norm at most 1 towards a goal on a ring of radius 0.5 to 1."""

    def __init__(self) -> None:
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.state: np.ndarray | None = None
        self.steps = 0

    def _get_obs(self) -> np.ndarray:
        return np.array(self.state, dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        angle, radius = self.np_random.uniform(0, 2 * np.pi), self.np_random.uniform(0.5, 1.0)
        position = self.np_random.uniform(-0.2, 0.2, size=2)
        self.state = np.concatenate([position, np.zeros(2), radius * np.array([np.cos(angle), np.sin(angle)])])
        self.steps = 0
        return self._get_obs(), {}

    def step(self, action):
        force = np.asarray(action, dtype=np.float64)
        norm = float(np.hypot(force[0], force[1]))
        force = force / norm if norm > 1.0 else force
        position, velocity, goal = self.state[:2], self.state[2:4], self.state[4:]
        velocity = 0.9 * velocity + 0.1 * force
        position = position + 0.1 * velocity
        self.state = np.concatenate([position, velocity, goal])
        self.steps += 1
        reward = -float(np.hypot(*(position - goal))) - 0.01 * float(force @ force)
        return self._get_obs(), reward, False, self.steps >= 100, {}


def point_mass_group(reflection: bool = False, name: str | None = None, **changes) -> RotationSpec:
    """The point mass's SO(2) (or O(2)), with optional changes to the declaration (to get it wrong)."""
    options = dict(
        obs_dim=6,
        action_dim=2,
        frame=(4, 5),
        obs_vectors=PAIRS,
        action_vectors=[(0, 1)],
        simulator="classic",
        state_dim=6,
        state_pairs=PAIRS,
        name=name or ("PointMass/O2" if reflection else "PointMass/SO2"),
    )
    if reflection:
        options.update(reflection_obs=MIRROR, reflection_action=np.diag([1.0, -1.0]), reflection_state=MIRROR)
    options.update(changes)
    return RotationSpec(**options)


if "PointMass-v0" not in gym.registry:
    gym.register("PointMass-v0", entry_point=PointMass, max_episode_steps=100)

"""Gymnasium wrappers for symmetry experiments."""

from __future__ import annotations

import math
import numbers
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_equivariant.groups import GroupLike, GroupSpec, resolve_group
from sb3_equivariant.groups.registry import env_group_name
from sb3_equivariant.groups.simulator import Simulator
from sb3_equivariant.groups.spec import CLOCK_SUFFIX, check_flat_box

#: Default period of ``GaitClock`` in seconds (see ``benchmarks/results/gait_clock_period.md``)
DEFAULT_PERIOD = 0.8


def _seconds(name: str, value: object) -> float:
    """A positive, finite number of seconds (Python's or numpy's), as a float; ``ValueError`` naming it otherwise."""
    if isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)):
        seconds = float(value)
        if math.isfinite(seconds) and seconds > 0:
            return seconds
    raise ValueError(f"GaitClock's {name} must be a positive number of seconds, got {value!r}")


class GaitClock(gym.Wrapper):
    """
    A gait clock: appends ``(cos phi, sin phi)`` to the observation. The phase ``phi`` advances by
    ``2 pi dt / period`` per step and is drawn uniformly from ``[0, 2 pi)`` at every reset, with the env's seeded
    random generator, so the initial-state distribution is the same for ``phi`` and ``phi + pi``.

    The clock does not act on the env; a mirror acts on it as ``phi -> phi + pi`` (both entries negated), which is
    again a symmetry of the clocked env, and one that leaves no state equal to its own image: at a symmetric body
    state an equivariant policy may then pick a leg, while what the left leg does now, the right leg does half a period
    later. The group of a clocked env is its group with a clock, ``GroupSpec.with_clock()``, registered as
    ``NAME+clock``; equivariant policies, ``SymmetricVecNormalize``, the baselines and the metrics find it through the
    wrapper's ``symmetry_group_name``, and ``check_symmetry`` mirrors and verifies the clock as part of the state.

    :param env: The env (flat ``Box`` observations)
    :param period: Gait period in seconds of simulated time
    :param dt: Seconds per step (default: the env's ``dt``, as MuJoCo envs have it)
    """

    def __init__(self, env: gym.Env, period: float = DEFAULT_PERIOD, dt: float | None = None) -> None:
        super().__init__(env)
        check_flat_box(env.observation_space, "GaitClock")
        base = env_group_name(env)
        if base is not None and base.endswith(CLOCK_SUFFIX):
            raise ValueError("this env already has a GaitClock: wrap it once")
        dt = getattr(env.unwrapped, "dt", None) if dt is None else dt
        if dt is None:
            raise ValueError(f"{type(env.unwrapped).__name__} has no dt: pass GaitClock(env, dt=seconds per step)")
        self.period, self.dt = _seconds("period", period), _seconds("dt", dt)
        #: How far the phase moves per step
        self.increment = 2 * math.pi * self.dt / self.period
        if not math.isfinite(self.increment) or self.increment <= 0:
            raise ValueError(
                f"GaitClock's phase step 2 pi dt / period is {self.increment} with dt={self.dt!r} and "
                f"period={self.period!r}: choose a period of a few steps or more (e.g. {DEFAULT_PERIOD} seconds)"
            )
        self.phase = 0.0
        #: The registry name of this env's group: the wrapped env's with a clock
        self.symmetry_group_name = None if base is None else base + CLOCK_SUFFIX
        box = env.observation_space
        assert isinstance(box, spaces.Box)
        self.observation_space = spaces.Box(
            np.concatenate([box.low, [-1.0, -1.0]]).astype(box.dtype),
            np.concatenate([box.high, [1.0, 1.0]]).astype(box.dtype),
            dtype=box.dtype,
        )

    def set_phase(self, phase: float) -> None:
        """Set the phase (radians, taken modulo 2 pi)."""
        self.phase = float(phase) % (2 * math.pi)

    def clock(self) -> np.ndarray:
        """The clock's observation entries, ``(cos phi, sin phi)``."""
        return np.array([math.cos(self.phase), math.sin(self.phase)])

    def observation(self, obs: np.ndarray) -> np.ndarray:
        """An observation of the wrapped env with the clock appended."""
        return np.concatenate([obs, self.clock()]).astype(self.observation_space.dtype)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.set_phase(self.np_random.uniform(0.0, 2 * math.pi))
        return self.observation(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.set_phase(self.phase + self.increment)
        return self.observation(obs), reward, terminated, truncated, info


class OneSideReset(gym.Wrapper):
    """
    Restrict initial states to one side of a mirror: after ``reset``, a state on the other side (by the sign of one
    observation coordinate that the mirror negates) is replaced by its mirror image, set in the simulator. With the
    same reset seed, ``side=+1`` and ``side=-1`` give exactly mirrored initial states.

    :param env: The environment (its group must carry simulator-state matrices)
    :param side: +1 or -1: the sign the coordinate must have
    :param coordinate: Observation coordinate that decides the side (default: the first one the mirror negates)
    :param group: Registry name or ``GroupSpec`` (default: the env id's); its element ``element`` is the mirror
    :param element: Index of the mirror (an element of order 2) in the group
    """

    def __init__(
        self,
        env: gym.Env,
        side: int = 1,
        coordinate: int | None = None,
        group: GroupLike | None = None,
        element: int = 1,
    ) -> None:
        super().__init__(env)
        spec = resolve_group(group, env, who="OneSideReset", rotations=False)
        assert isinstance(spec, GroupSpec)  # rotations=False refuses the others
        if spec.state is None or spec.simulator is None:
            raise ValueError(f"group '{spec.name}' has no simulator-state matrices: OneSideReset cannot mirror a state")
        if side not in (1, -1):
            raise ValueError(f"side must be +1 or -1, got {side}")
        mirror = spec.obs.matrices[element]
        if not np.allclose(mirror @ mirror, np.eye(spec.obs_dim)):
            raise ValueError(f"element {element} of group '{spec.name}' is not a mirror (its square is not the identity)")
        negated = [i for i in range(spec.obs_dim) if np.isclose(mirror[i, i], -1.0)]
        if coordinate is None:
            if not negated:
                raise ValueError(f"element {element} of group '{spec.name}' negates no coordinate: pass coordinate=")
            coordinate = negated[0]
        if coordinate not in negated:
            raise ValueError(f"the mirror does not negate observation coordinate {coordinate}; it negates {negated}")
        self.side, self.coordinate = side, coordinate
        self._state_mirror = spec.state.matrices[element]
        self._simulator = Simulator(env, spec.simulator, spec.state_angles)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        if obs[self.coordinate] * self.side < 0:
            self._simulator.set_state(self._state_mirror @ self._simulator.get_state())
            obs = self._simulator.observe().astype(self.observation_space.dtype)
        return obs, info


class SuccessInfo(gym.Wrapper):
    """
    Says whether an episode succeeded as SB3's evaluation reads it, ``info["is_success"]``, for an env that says it
    as ``info["success"]`` (gymnasium-robotics' mazes), so that evaluations record success rates.

    :param env: The env
    """

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        if "success" in info and "is_success" not in info:
            info = {**info, "is_success": bool(info["success"])}
        return obs, reward, terminated, truncated, info


class GoalProgress(gym.Wrapper):
    """
    A dense reward for a walker learning to reach goals in a gymnasium-robotics maze (AntMaze): the decrease of the
    distance from ``achieved_goal`` to ``desired_goal`` per second, plus the body's healthy reward, minus its control
    cost (both as the walker reports them, ``info["reward_survive"]`` and ``info["reward_ctrl"]``). An Ant that falls
    over (leaves its healthy height range) earns no healthy reward for the rest of the episode, which the maze does not
    end: ending it here would hide the episode from SB3's ``Monitor``, which rl_zoo3 puts below an ``env_wrapper``. The
    progress is potential-based (it sums to the distance covered), and every term is invariant under the maze's
    symmetries (a distance, a height, a sum of squared actions), so the maze's group is a symmetry of the task it
    makes. ``info["success"]`` is passed on as ``info["is_success"]``, as ``SuccessInfo`` does.

    :param env: A maze env with a walker (``env.unwrapped.ant_env``) and ``Dict`` observations with goals
    :param progress_weight: Weight of the progress term, per metre per second
    """

    def __init__(self, env: gym.Env, progress_weight: float = 1.0) -> None:
        super().__init__(env)
        walker = getattr(env.unwrapped, "ant_env", None)
        if walker is None or not hasattr(walker, "is_healthy"):
            name = env.spec.id if env.spec else type(env.unwrapped).__name__
            raise ValueError(
                f"GoalProgress is for gymnasium-robotics' AntMaze envs (a walker with a healthy range), not {name}"
            )
        self.walker = walker
        self.progress_weight = float(progress_weight)
        self._distance = 0.0

    @staticmethod
    def _goal_distance(obs: dict[str, np.ndarray]) -> float:
        return float(np.linalg.norm(np.asarray(obs["achieved_goal"]) - np.asarray(obs["desired_goal"])))

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._distance = self._goal_distance(obs)
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, _, terminated, truncated, info = self.env.step(action)
        distance = self._goal_distance(obs)
        progress = (self._distance - distance) / self.walker.dt
        self._distance = distance
        reward = self.progress_weight * progress + float(info["reward_survive"]) + float(info["reward_ctrl"])
        info = {**info, "reward_progress": progress, "is_success": bool(info.get("success", False))}
        return obs, reward, terminated, truncated, info

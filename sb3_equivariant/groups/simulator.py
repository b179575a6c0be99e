"""
Read, set and observe the simulator state of an environment, for ``check_symmetry`` (numpy only, no torch).

A ``GroupSpec``'s ``state_matrices`` act on a *simulator state vector*; ``spec.simulator`` says what that vector is:

- ``"classic"``: ``env.unwrapped.state`` (CartPole, Acrobot, Pendulum, MountainCar), observed with the env's own
  ``_get_obs()`` / ``_get_ob()`` if it has one, else as ``np.array(state, dtype=np.float32)`` (what CartPole returns).
- ``"mujoco"``: ``concatenate(data.qpos, data.qvel)``, set with ``env.unwrapped.set_state(qpos, qvel)`` and observed
  with ``env.unwrapped._get_obs()``. Setting a state zeroes the controls and computes the contact forces of the new
  state (``mj_rnePostConstraint``), so that what is observed before stepping is a function of the state alone. Like
  Gymnasium's ``set_state``, this leaves actuator activations, ``time`` and mocap bodies alone: they are not part of
  the checked state.

- ``"maze"``: a gymnasium-robotics maze (PointMaze, AntMaze): its agent's ``concatenate(data.qpos, data.qvel)``
  (the agent is the maze's ``point_env`` or ``ant_env``, a MuJoCo env, set as ``"mujoco"`` sets one) followed by the
  goal ``(x, y)``, observed as the maze observes it (a ``Dict``).

Coordinates listed as ``angles`` (free hinge joints) appear in the state vector as ``(cos q, sin q)`` in place of
``q``, so that rotating the joint is a linear map of the vector; setting the state takes ``q = atan2(sin, cos)``.

An env with a gait clock (a wrapper with ``phase``, ``set_phase`` and ``increment``, as ``GaitClock`` has) has the
clock in its state: ``(cos phi, sin phi)`` after the simulator's own entries, appended to what is observed, set with
the rest, and advanced by a step as the wrapper advances it.
"""

from __future__ import annotations

from typing import Any, Protocol, TypeGuard

import gymnasium as gym
import numpy as np

from sb3_equivariant.groups.keys import KeyLayout
from sb3_equivariant.groups.spec import SIMULATORS


class Clock(Protocol):
    """What a gait clock wrapper (``GaitClock``) has: its phase in radians, the phase's step, and a setter."""

    phase: float
    increment: float

    def set_phase(self, phase: float) -> None: ...


def _is_clock(env: gym.Env) -> TypeGuard[Clock]:
    return all(hasattr(env, a) for a in ("phase", "set_phase", "increment"))


class Simulator:
    """
    Access to the simulator state of an environment, bypassing its wrappers (time limit, order enforcing, checker).

    :param env: The environment (wrapped or not); its ``unwrapped`` env is driven directly
    :param simulator: ``"classic"`` or ``"mujoco"``, one of ``SIMULATORS`` (see the module docstring)
    :param angles: Raw state coordinates held as ``(cos, sin)`` pairs (see the module docstring)
    :param keys: For an env with ``Dict`` observations, the group's key layout: observations are flattened by it
    """

    def __init__(self, env: gym.Env, simulator: str, angles: tuple[int, ...] = (), keys: KeyLayout | None = None) -> None:
        if simulator not in SIMULATORS:
            raise ValueError(f"unknown simulator {simulator!r}; expected one of {SIMULATORS}")
        self.env = env
        unwrapped: Any = env.unwrapped  # a classic-control or MuJoCo env, read by its own attributes
        self.unwrapped = unwrapped
        #: How the simulator state is read and set: one of ``SIMULATORS``
        self.simulator = simulator
        self.angles = tuple(sorted(angles))
        self.keys = keys
        #: The MuJoCo env whose state is set: the env itself, or a maze's agent (``None`` for a classic env)
        self.mujoco: Any = _mujoco_env(unwrapped, simulator)
        if simulator == "classic":
            self._obs_fn = getattr(self.unwrapped, "_get_obs", None) or getattr(self.unwrapped, "_get_ob", None)
        elif simulator == "maze":
            self._obs_fn = lambda: unwrapped._get_obs(_array(self.mujoco._get_obs()))
        else:
            self._obs_fn = unwrapped._get_obs
        clocks = [w for w in _wrappers(env) if _is_clock(w)]
        if len(clocks) > 1:
            raise ValueError("the env has more than one gait clock")
        #: The env's gait clock, if it has one
        self.clock = clocks[0] if clocks else None

    def get_state(self) -> np.ndarray:
        """The current simulator state vector (a float64 copy)."""
        raw = self._raw_state()
        parts, start = [], 0
        for i in self.angles:
            parts += [raw[start:i], [np.cos(raw[i]), np.sin(raw[i])]]
            start = i + 1
        return np.concatenate([*parts, raw[start:], self._clock()])

    def _clock(self) -> np.ndarray:
        if self.clock is None:
            return np.zeros(0)
        return np.array([np.cos(self.clock.phase), np.sin(self.clock.phase)])

    def _decode(self, state: np.ndarray) -> np.ndarray:
        """The raw state of a state vector: each ``(cos, sin)`` pair back to its angle."""
        parts, start = [], 0
        for k, i in enumerate(self.angles):
            at = i + k  # where angle i's pair sits in the state vector
            parts += [state[start:at], [np.arctan2(state[at + 1], state[at])]]
            start = at + 2
        return np.concatenate([*parts, state[start:]])

    def _raw_state(self) -> np.ndarray:
        if self.simulator == "classic":
            if getattr(self.unwrapped, "state", None) is None:
                raise ValueError(
                    f"simulator 'classic' reads env.unwrapped.state, but {type(self.unwrapped).__name__} has none "
                    "(is it a classic-control env, and was it reset?)"
                )
            return np.array(self.unwrapped.state, dtype=np.float64).ravel()
        data = self.mujoco.data
        goal = self.unwrapped.goal if self.simulator == "maze" else np.zeros(0)
        return np.concatenate([data.qpos, data.qvel, goal]).astype(np.float64)

    @property
    def state_dim(self) -> int:
        """Length of the simulator state vector."""
        if self.simulator == "classic":
            return len(self.get_state())
        goal = 2 if self.simulator == "maze" else 0
        return int(self.mujoco.model.nq + self.mujoco.model.nv) + goal + len(self.angles) + len(self._clock())

    def set_state(self, state: np.ndarray) -> None:
        """
        Put the simulator in a state, as if it had just been reached without terminating.

        :param state: Simulator state vector, shape (state_dim,)
        """
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (self.state_dim,):
            raise ValueError(f"simulator state has shape {state.shape}, expected ({self.state_dim},)")
        if self.clock is not None:
            self.clock.set_phase(np.arctan2(state[-1], state[-2]))
            state = state[:-2]
        state = self._decode(state)
        if self.simulator == "classic":
            self.unwrapped.state = state.copy()
            if hasattr(self.unwrapped, "steps_beyond_terminated"):
                # CartPole counts steps after termination (reward 0 and a warning); a set state is a fresh one
                self.unwrapped.steps_beyond_terminated = None
            return
        import mujoco

        model, data = self.mujoco.model, self.mujoco.data
        if self.simulator == "maze":
            self.unwrapped.goal, state = state[-2:].copy(), state[:-2]
            self.unwrapped.update_target_site_pos()
        # Forces observed before stepping (contact forces, actuator forces) are those of this state at rest: no
        # control left over from the last step, and contact forces computed, not stale
        data.ctrl[:] = 0.0
        self.mujoco.set_state(state[: model.nq], state[model.nq :])
        mujoco.mj_rnePostConstraint(model, data)
        # The constraint solver starts from the last step's accelerations; give every copy the same (zero) start
        data.qacc_warmstart[:] = 0.0

    def observe(self) -> np.ndarray:
        """The observation of the current state, as float64."""
        if self._obs_fn is not None:
            obs = self._flat(self._obs_fn())
        else:
            obs = np.array(np.array(self.unwrapped.state, dtype=np.float32), dtype=np.float64)
        return np.concatenate([obs, self._clock()])

    def _flat(self, obs: Any) -> np.ndarray:
        """An observation as a flat float64 array (a ``Dict`` one's keys concatenated in the group's order)."""
        if self.keys is not None and isinstance(obs, dict):
            return self.keys.flatten(obs)[0].astype(np.float64)
        return np.array(obs, dtype=np.float64)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool]:
        """
        One step of the unwrapped env (no time limit, no step counter).

        :param action: Action in the env's action space
        :return: next observation (float64), reward, terminated, truncated
        """
        obs, reward, terminated, truncated, _ = self.unwrapped.step(action)
        if self.clock is not None:
            self.clock.set_phase(self.clock.phase + self.clock.increment)
        return np.concatenate([self._flat(obs), self._clock()]), float(reward), bool(terminated), bool(truncated)


def _mujoco_env(unwrapped: Any, simulator: str) -> Any:
    """The MuJoCo env a simulator sets the state of: the env (``"mujoco"``), a maze's agent (``"maze"``), or ``None``."""
    if simulator == "classic":
        return None
    name = type(unwrapped).__name__
    found = unwrapped
    if simulator == "maze":
        found = getattr(unwrapped, "point_env", None) or getattr(unwrapped, "ant_env", None)
        if found is None:
            raise ValueError(f"simulator 'maze' needs a gymnasium-robotics maze (PointMaze, AntMaze), but {name} is not one")
    if not (hasattr(found, "data") and hasattr(found, "set_state")):
        raise ValueError(f"simulator 'mujoco' needs a MuJoCo env (with `data` and `set_state`), but {name} is not one")
    return found


def _array(obs: Any) -> Any:
    """A maze agent's observation (PointMaze's point returns it with an info dict)."""
    return obs[0] if isinstance(obs, tuple) else obs


def _wrappers(env: gym.Env) -> list[gym.Env]:
    """The env and every env it wraps, outermost first."""
    chain = [env]
    while isinstance(chain[-1], gym.Wrapper):
        chain.append(chain[-1].env)
    return chain

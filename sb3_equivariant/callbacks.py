"""SB3 callbacks that log equivariance errors and the cumulative average return (usable from rl_zoo3 YAML files)."""

from __future__ import annotations

import csv
from collections import deque
from pathlib import Path
from typing import cast

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_equivariant.algorithms import algorithm_of
from sb3_equivariant.groups import GroupSpec
from sb3_equivariant.metrics import (
    Observations,
    model_group,
    off_grid_equivariance_error,
    policy_equivariance_error,
    q_invariance_error,
    value_invariance_error,
)
from sb3_equivariant.nn import ResidualPathway


class _CsvLog:
    """Rows appended to a CSV file (header first), flushed at once so that an interrupted run keeps what it logged."""

    def __init__(self, path: str | Path | None, header: list[str]) -> None:
        self.path = Path(path) if path is not None else None
        self._start(header)

    def _start(self, header: list[str]) -> None:
        """The file holding only the header."""
        self.header = header
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("w", newline="") as f:
                csv.writer(f).writerow(header)

    def extend_header(self, columns: list[str]) -> None:
        """Add columns to the header (before the first row is written: the file is started again)."""
        self._start(self.header + columns)

    def write(self, row: list) -> None:
        if self.path is not None:
            with self.path.open("a", newline="") as f:
                csv.writer(f).writerow(row)


class StepRecorder(VecEnvWrapper):
    """
    The last observations and infos of a VecEnv, for callbacks of an algorithm that keeps no buffer and calls them
    without its ``locals`` (ARS, whose candidates run in ``evaluate_policy``): they see the env's steps through it.

    :param venv: The algorithm's env
    :param n_states: How many of the last observations it keeps
    """

    def __init__(self, venv: VecEnv, n_states: int) -> None:
        super().__init__(venv)
        self.states: deque[np.ndarray] = deque(maxlen=n_states)
        self.infos: list[dict] = []  # the last step's

    def reset(self) -> VecEnvObs:
        obs = self.venv.reset()
        self.states.extend(np.asarray(obs))
        self.infos = []
        return obs

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        self.states.extend(np.asarray(obs))
        self.infos = infos
        return obs, rewards, dones, infos


def _sampled(stored: np.ndarray | dict[str, np.ndarray], n: int, n_states: int, rng: np.random.Generator) -> Observations:
    """
    ``n_states`` of the first ``n`` observations of a rollout buffer (all envs' steps in one row each), drawn without
    replacement; a ``DictRolloutBuffer``'s are arrays by key.
    """
    arrays = stored if isinstance(stored, dict) else {"": stored}
    chosen = rng.choice(n, min(n_states, n), replace=False)
    taken = {key: value.reshape(-1, *value.shape[2:])[:n][chosen] for key, value in arrays.items()}
    return taken if isinstance(stored, dict) else taken[""]


def recorded_steps(model: BaseAlgorithm, n_states: int = 256) -> StepRecorder | None:
    """
    For a model whose algorithm keeps no buffer, its env wrapped once in a ``StepRecorder`` that keeps at least
    ``n_states`` observations (``None`` for any other model, or one without an env). Candidates ARS evaluates in
    worker processes (``async_eval``) are not seen.
    """
    if algorithm_of(model).has_buffer or model.env is None:
        return None
    if not isinstance(model.env, StepRecorder):
        model.env = StepRecorder(model.env, n_states)
    recorder = model.env
    if (recorder.states.maxlen or 0) < n_states:
        recorder.states = deque(recorder.states, maxlen=n_states)
    return recorder


class EquivarianceCallback(BaseCallback):
    """
    Every ``eval_freq`` timesteps, log ``equivariance/policy`` and ``equivariance/value`` (on-policy) or
    ``equivariance/q`` (off-policy with critics) to SB3's logger, measured on up to ``n_states`` states from the
    rollout or replay buffer (and actions, for Q), or for ARS, which keeps none, the last states of its env
    (``StepRecorder``); for DQN and QR-DQN, ``equivariance/policy`` is the error of the
    Q-values permuted with the actions (see ``policy_equivariance_error``), and there is no ``q``. Works for plain
    and equivariant models alike: for a plain one it shows what the network gets wrong. A relaxed policy
    (``RelaxedEquivMlpPolicy``) also gets ``equivariance/free_pathway``, the mean squared output of its free pathway
    on those states: its drift from the exact network.

    :param eval_freq: Timesteps between measurements
    :param n_states: Number of buffer states to measure on
    :param group: Group to measure against (registry name or ``GroupSpec``); default: the policy's own or the env id's
    :param log_path: Optional CSV file that also receives every measurement (timestep, policy, value or q, and
        policy_off_grid with ``off_grid``)
    :param off_grid: Also log ``equivariance/policy_off_grid``, the policy's error to rotations between the grid
        angles of a C_N group (``off_grid_equivariance_error``; the group needs a ``rotation_generator``)
    :param verbose: Verbosity level
    """

    def __init__(
        self,
        eval_freq: int = 5000,
        n_states: int = 256,
        *,
        group: str | GroupSpec | None = None,
        log_path: str | None = None,
        off_grid: bool = False,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.off_grid = off_grid
        if eval_freq <= 0 or n_states <= 0:
            raise ValueError(f"eval_freq and n_states must be positive, got {eval_freq} and {n_states}")
        self.eval_freq, self.n_states, self.group, self.log_path = eval_freq, n_states, group, log_path
        self._last = -eval_freq
        self.history: list[dict[str, float]] = []
        self._csv: _CsvLog | None = None
        self._second: str | None = None  # what is measured beside the policy: "value", "q" or nothing
        self._steps: StepRecorder | None = None

    def _init_callback(self) -> None:
        measures = algorithm_of(self.model).measures
        self._second = "value" if "values" in measures else "q" if {"q_values", "quantiles"} & set(measures) else None
        if self.off_grid:
            model_group(self.model, self.group).rotation(0.0)  # a clear error now, not at the first measurement
        extra = (["policy_off_grid"] if self.off_grid else []) + (["free_pathway"] if self._pathway() is not None else [])
        second = [self._second] if self._second is not None else []  # DQN's policy error is its Q-values'
        self._csv = _CsvLog(self.log_path, ["timestep", "policy", *second, *extra])
        self._steps = recorded_steps(self.model, self.n_states)

    def _pathway(self) -> ResidualPathway | None:
        """The free pathway of a relaxed policy's actor (the online one: built before any target), if it has one."""
        return next((m for m in self.model.policy.modules() if isinstance(m, ResidualPathway)), None)

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        # the rollout (on-policy) or the replay buffer (off-policy) holds fresh states here
        if self.num_timesteps - self._last >= self.eval_freq:
            self._last = self.num_timesteps
            self.measure()

    def _states(self) -> tuple[Observations, np.ndarray | None] | None:
        rng = np.random.default_rng(self.num_timesteps)
        if self._steps is not None:
            return (np.array(self._steps.states), None) if self._steps.states else None
        if isinstance(self.model, OnPolicyAlgorithm):
            buffer = self.model.rollout_buffer
            n = buffer.buffer_size if buffer.full else buffer.pos
            if hasattr(self.model.policy, "lstm_hidden_state_shape"):  # recurrent: the first env's steps, in order
                return (buffer.observations[: min(n, self.n_states), 0], None) if n else None
            return (_sampled(buffer.observations, n * buffer.n_envs, self.n_states, rng), None) if n else None
        replay = cast(OffPolicyAlgorithm, self.model).replay_buffer  # not on-policy: the states are in a replay buffer
        if not isinstance(replay, ReplayBuffer) or replay.size() == 0:
            return None
        if isinstance(replay, HerReplayBuffer) and not np.any(replay.ep_length > 0):
            return None  # HER samples finished episodes only
        batch = replay.sample(min(self.n_states, replay.size() * replay.n_envs), env=self.model._vec_normalize_env)
        obs = batch.observations
        if isinstance(obs, dict):  # a DictReplayBuffer's (HerReplayBuffer's) samples
            return {key: value.cpu().numpy() for key, value in obs.items()}, batch.actions.cpu().numpy()
        return obs.cpu().numpy(), batch.actions.cpu().numpy()

    def measure(self) -> dict[str, float] | None:
        """Measure now and log; ``None`` when no buffer state is available yet."""
        states = self._states()
        if states is None:
            return None
        obs, actions = states
        errors = {"timestep": float(self.num_timesteps), "policy": policy_equivariance_error(self.model, obs, self.group)}
        if self._second == "value":
            errors["value"] = value_invariance_error(self.model, obs, self.group)
        elif self._second == "q" and actions is not None:
            errors["q"] = q_invariance_error(self.model, obs, actions, self.group)
        if self.off_grid:
            errors["policy_off_grid"] = off_grid_equivariance_error(self.model, obs, group=self.group)
        pathway = self._pathway()
        if pathway is not None:  # how far a relaxed actor has moved from its exact part: mean |free(s)|^2
            with th.no_grad():
                free = pathway.free(th.as_tensor(obs, dtype=th.float32, device=self.model.device))
            errors["free_pathway"] = float(free.pow(2).sum(-1).mean())
        for key, value in errors.items():
            if key != "timestep":
                self.logger.record(f"equivariance/{key}", value)
        self.history.append(errors)
        if self._csv is not None:
            self._csv.write(list(errors.values()))
        return errors


class CumulativeReturnCallback(BaseCallback):
    """
    Log ``rollout/cumulative_return``, the mean return over all training episodes so far, and, with a ``threshold``,
    ``rollout/threshold_timestep``: the timestep at which the mean of the last ``window`` training episodes first
    reaches it. Episodes are read from ``Monitor`` infos (ARS's through ``StepRecorder``). For an env whose last info
    of an episode says whether it succeeded (``is_success``, as SB3's evaluation reads it, or ``success``, as
    gymnasium-robotics' mazes say it), also ``rollout/cumulative_success``, the success rate of all training episodes
    so far (and the CSV's ``success`` and ``cumulative_success`` columns). Safe when ``on_training_end`` runs more than
    once (rl_zoo3 does that).

    :param threshold: Return to reach (optional)
    :param window: Episodes averaged for the threshold
    :param log_path: Optional CSV file receiving every episode (timestep, return, cumulative mean)
    :param verbose: Verbosity level (1: print when the threshold is reached and at the end)
    """

    def __init__(
        self, threshold: float | None = None, window: int = 10, log_path: str | None = None, verbose: int = 0
    ) -> None:
        super().__init__(verbose)
        self.threshold, self.window, self.log_path = threshold, window, log_path
        self.returns: list[float] = []
        self.successes: list[float] = []
        self.threshold_timestep: int | None = None
        self._reported = False
        self._csv: _CsvLog | None = None
        self._steps: StepRecorder | None = None

    def _init_callback(self) -> None:
        self._csv = _CsvLog(self.log_path, ["timestep", "return", "cumulative_return"])
        self._steps = recorded_steps(self.model, n_states=0)  # its infos only

    @property
    def cumulative_return(self) -> float:
        """Mean return over all episodes so far (``nan`` before the first one ends)."""
        return float(np.mean(self.returns)) if self.returns else float("nan")

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", []) if self._steps is None else self._steps.infos:
            if "episode" not in info:
                continue
            self.returns.append(float(info["episode"]["r"]))
            row = [self.num_timesteps, self.returns[-1], self.cumulative_return, *self._success(info)]
            if self._csv is not None:
                self._csv.write(row)
            recent = self.returns[-self.window :]
            reached = self.threshold is not None and len(recent) == self.window and np.mean(recent) >= self.threshold
            if reached and self.threshold_timestep is None:
                self.threshold_timestep = self.num_timesteps
                if self.verbose:
                    print(f"mean of the last {self.window} episodes reached {self.threshold} at {self.num_timesteps} steps")
        if self.returns:
            self.logger.record("rollout/cumulative_return", self.cumulative_return)
        if self.successes:
            self.logger.record("rollout/cumulative_success", float(np.mean(self.successes)))
        if self.threshold_timestep is not None:
            self.logger.record("rollout/threshold_timestep", self.threshold_timestep)
        return True

    def _success(self, info: dict) -> list[float]:
        """An episode's success and the success rate so far, from its last info (nothing for an env without one)."""
        success = info.get("is_success", info.get("success"))
        if success is None:
            return []
        if not self.successes and self._csv is not None:
            self._csv.extend_header(["success", "cumulative_success"])
        self.successes.append(float(success))
        return [self.successes[-1], float(np.mean(self.successes))]

    def _on_training_end(self) -> None:
        if self._reported:
            return
        self._reported = True
        if self.verbose:
            reached = self.threshold_timestep if self.threshold_timestep is not None else "not reached"
            episodes = len(self.returns)
            print(f"cumulative average return {self.cumulative_return:.1f} over {episodes} episodes; threshold: {reached}")

"""
The export of a recurrent policy (sb3-contrib's RecurrentPPO): one step of the deterministic actor as a graph from the
observation, the actor LSTM's hidden and cell states and the episode starts to the action and the next states, as
``model.predict(obs, state=..., episode_start=..., deterministic=True)`` computes them; checked over sequences.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import BasePolicy

from sb3_equivariant.export import DeterministicActor, _observations
from sb3_equivariant.extras import require_extras
from sb3_equivariant.groups import GroupSpec, Symmetry, resolve_group
from sb3_equivariant.metrics import measured_elements

#: The graph's inputs and outputs, by name
INPUTS = ["observation", "hidden", "cell", "episode_start"]
OUTPUTS = ["action", "hidden_out", "cell_out"]
#: Their batch axes (the states are ``(n_layers, batch, hidden_size)``)
BATCH_AXES = {"observation": 0, "hidden": 1, "cell": 1, "episode_start": 0, "action": 0, "hidden_out": 1, "cell_out": 1}
#: Envs side by side in the sequences an export is checked on
CHECKED_ENVS = 8

Step = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


class RecurrentActor(DeterministicActor):
    """
    One step of a recurrent policy's deterministic actor: ``(observation, hidden, cell, episode_start)`` to
    ``(action, hidden_out, cell_out)``; an episode start zeroes the states first, as ``predict`` does.

    :param model: The RecurrentPPO model
    """

    @staticmethod
    def _own_policy(model: BaseAlgorithm) -> BasePolicy:
        from sb3_equivariant.policies.recurrent import lstm_options

        recurrent: Any = model.policy
        policy = type(recurrent)(**{**recurrent._get_constructor_parameters(), **lstm_options(recurrent)})
        policy.load_state_dict(recurrent.state_dict())
        return policy

    def forward(  # type: ignore[override]  # a step takes the states beside the observation
        self, observation: th.Tensor, hidden: th.Tensor, cell: th.Tensor, episode_start: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        keep = (1.0 - episode_start).view(1, -1, 1)
        # the starts are applied here, so that the policy's one-step path is the graph's
        policy: Any = self.policy  # a recurrent one, whose _predict takes and returns the states
        actions, (hidden, cell) = policy._predict(
            observation, (keep * hidden, keep * cell), th.zeros_like(episode_start), deterministic=True
        )
        if not self.discrete:
            actions = th.maximum(th.minimum(actions, self.high), self.low)
        return actions, hidden, cell


def example_inputs(model: BaseAlgorithm, batch: int = 4) -> tuple[th.Tensor, ...]:
    """Inputs a graph is traced with: observations, zero states and no episode start."""
    layers, hidden_size = _state_sizes(model)
    states = th.zeros(layers, batch, hidden_size)
    return th.as_tensor(_observations(model, batch, seed=1)), states, states.clone(), th.zeros(batch)


def _state_sizes(model: BaseAlgorithm) -> tuple[int, int]:
    """The LSTM layers and hidden units of a recurrent model's states."""
    shape: tuple[int, int, int] = getattr(model.policy, "lstm_hidden_state_shape")  # noqa: B009  (sb3-contrib's)
    return shape[0], shape[2]


def _loaded(path: str | Path, export_format: str) -> Step:
    """The exported step, loaded once, as a function of numpy arrays."""
    if export_format == "torchscript":
        graph = th.jit.load(str(path))

        def run(*arrays: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            with th.no_grad():
                action, hidden, cell = graph(*map(th.as_tensor, arrays))
            return action.numpy(), hidden.numpy(), cell.numpy()

        return run
    require_extras("checking an ONNX export", "export")
    import onnxruntime

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return lambda *arrays: tuple(session.run(None, dict(zip(INPUTS, arrays))))


def _rollout(step: Step, obs: np.ndarray, starts: np.ndarray, shape: tuple[int, int]) -> list[np.ndarray]:
    """The actions and states of the exported step over a sequence (steps, envs, obs_dim), from the zero state."""
    hidden = cell = np.zeros((shape[0], obs.shape[1], shape[1]), dtype=np.float32)
    out = []
    for t in range(len(obs)):
        action, hidden, cell = step(obs[t], hidden, cell, starts[t])
        out.append(np.concatenate([action.reshape(len(action), -1), hidden.swapaxes(0, 1).reshape(len(action), -1),
                                   cell.swapaxes(0, 1).reshape(len(action), -1)], axis=1))  # fmt: skip
    return out


def measure(
    model: BaseAlgorithm, path: str | Path, export_format: str, *, n: int, seed: int, group: Symmetry | None
) -> dict[str, float]:
    """
    ``predict_error``: the exported step's actions and states over sequences of ``n / CHECKED_ENVS`` steps (with
    episode starts inside) against ``predict``'s; ``equivariance_error``: the mirrored sequences' actions and states
    against the mirrored ones, from the zero state (``nan`` for a plain policy). Both relative to the largest entry.
    """
    steps = max(n // CHECKED_ENVS, 2)
    rng = np.random.default_rng(seed)
    obs = _observations(model, steps * CHECKED_ENVS, seed).reshape(steps, CHECKED_ENVS, -1)
    starts = (rng.random((steps, CHECKED_ENVS)) < 0.1).astype(np.float32)
    starts[0] = 1.0
    layers, hidden_size = _state_sizes(model)
    got = _rollout(_loaded(path, export_format), obs, starts, (layers, hidden_size))
    state, expected = None, []
    for t in range(steps):
        action, state = model.predict(obs[t], state=state, episode_start=starts[t].astype(bool), deterministic=True)
        assert state is not None  # a recurrent model's predict returns its states
        flat = [np.asarray(action, dtype=np.float32).reshape(CHECKED_ENVS, -1)] + [
            s.swapaxes(0, 1).reshape(CHECKED_ENVS, -1) for s in state
        ]
        expected.append(np.concatenate(flat, axis=1))
    scale = max(1.0, max(float(np.abs(e).max()) for e in expected))
    errors = {"predict_error": max(float(np.abs(g - e).max()) for g, e in zip(got, expected)) / scale}
    group = group if group is not None else getattr(model.policy, "group_spec", None)
    errors["equivariance_error"] = float("nan")
    if group is not None:
        errors["equivariance_error"] = _equivariance(resolve_group(group), path, export_format, obs, starts, got, model)
    return errors


def _equivariance(
    group: Symmetry, path: str | Path, export_format: str, obs: np.ndarray, starts: np.ndarray, got: list, model: BaseAlgorithm
) -> float:
    """Largest error of the mirrored sequences' steps (actions by ``G``, states by the regular representation)."""
    assert isinstance(group, GroupSpec)  # a recurrent policy takes finite groups only
    layers, hidden_size = _state_sizes(model)
    step, worst = _loaded(path, export_format), 0.0
    scale = max(1.0, max(float(np.abs(g).max()) for g in got))
    discrete = model.action_space.shape == ()
    for g, (move, action_matrix, _) in enumerate(measured_elements(group)):
        regular = np.kron(np.eye(hidden_size // group.order), group.obs.regular().matrices[g])
        moved = _rollout(step, move(obs), starts, (layers, hidden_size))
        for base, image in zip(got, moved):
            n_actions = 1 if discrete else action_matrix.shape[0]
            action, states = base[:, :n_actions], base[:, n_actions:].reshape(len(base), -1, hidden_size)
            mirrored = np.argmax(action_matrix, axis=1)[action.astype(int)] if discrete else action @ action_matrix.T
            expected = np.concatenate([mirrored.reshape(len(base), -1), (states @ regular.T).reshape(len(base), -1)], 1)
            worst = max(worst, float(np.abs(image - expected).max()) / scale)
    return worst

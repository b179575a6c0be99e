"""
Deployment: the deterministic actor of an SB3 model (equivariant or plain; PPO, A2C, TD3, DDPG, SAC, TQC) as a
TorchScript or ONNX graph from observations to the actions ``model.predict(obs, deterministic=True)`` returns, with a
dynamic batch axis, checked against ``predict`` and for equivariance before it is written.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

from sb3_equivariant.extras import require_extras
from sb3_equivariant.files import atomic_path
from sb3_equivariant.groups import resolve_group
from sb3_equivariant.groups.registry import AnyGroup
from sb3_equivariant.metrics import measured_elements
from sb3_equivariant.nn import set_weight_cache

FORMATS = ("torchscript", "onnx")


class DeterministicActor(nn.Module):
    """
    Observations to the actions ``model.predict(obs, deterministic=True)`` returns: the most likely ``Discrete``
    action, or the ``Box`` action (the Gaussian mean clipped to the bounds for PPO and A2C; the squashed action
    rescaled to the bounds for TD3, DDPG, SAC and TQC).

    :param model: The SB3 model
    """

    low: th.Tensor
    high: th.Tensor

    def __init__(self, model: BaseAlgorithm) -> None:
        super().__init__()
        # a policy of its own, rebuilt from the model's constructor parameters and weights: the model is left as it is
        self.policy = type(model.policy)(**model.policy._get_constructor_parameters())
        self.policy.load_state_dict(model.policy.state_dict())
        self.policy.to("cpu").set_training_mode(False)
        self.policy.requires_grad_(False)  # an exported graph's outputs carry no autograd history
        set_weight_cache(self.policy, False)  # the graph assembles the weights from the coefficients (folded in ONNX)
        self.on_policy = isinstance(model.policy, ActorCriticPolicy)
        space = model.action_space
        self.discrete = isinstance(space, spaces.Discrete)
        if not self.discrete:
            assert isinstance(space, spaces.Box), f"only Discrete and Box actions are exported, not {space}"
            self.register_buffer("low", th.as_tensor(space.low, dtype=th.float32))
            self.register_buffer("high", th.as_tensor(space.high, dtype=th.float32))

    def forward(self, observation: th.Tensor) -> th.Tensor:
        if self.on_policy:
            actions = self.policy(observation, deterministic=True)[0]
            return actions if self.discrete else th.maximum(th.minimum(actions, self.high), self.low)
        scaled = self.policy._predict(observation, deterministic=True)
        return self.low + 0.5 * (scaled + 1.0) * (self.high - self.low)


def _observations(model: BaseAlgorithm, n: int, seed: int) -> np.ndarray:
    """Random observations in the observation space (standard normal where it is unbounded)."""
    space = model.observation_space
    assert isinstance(space, spaces.Box), f"only Box observations are exported, not {space}"
    rng = np.random.default_rng(seed)
    low, high = np.broadcast_to(space.low, space.shape), np.broadcast_to(space.high, space.shape)
    obs = rng.normal(size=(n, *space.shape))
    bounded = np.isfinite(low) & np.isfinite(high)
    obs[:, bounded] = rng.uniform(low[bounded], high[bounded], size=(n, int(bounded.sum())))
    return obs.astype(np.float32)


def _loaded(path: Path, kind: str) -> Callable[[np.ndarray], np.ndarray]:
    """The exported graph, loaded once, as a function of a batch of observations."""
    if kind == "torchscript":
        graph = th.jit.load(str(path))

        def run(obs: np.ndarray) -> np.ndarray:
            with th.no_grad():
                return graph(th.as_tensor(obs)).numpy()

        return run
    require_extras("checking an ONNX export", "export")
    import onnxruntime

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return lambda obs: session.run(None, {"observation": obs})[0]


def _group_errors(group: AnyGroup, obs: np.ndarray, act, discrete: bool) -> float:
    """
    Largest ``|a(F_g s) - G_g a(s)|`` over the group (a continuous one's at random angles, see
    ``measured_elements``), relative to the largest action.
    """
    base = act(obs)
    scale = max(float(np.abs(base).max()), 1.0)
    worst = 0.0
    for obs_matrix, action_matrix, _ in measured_elements(group):
        moved = act((obs @ obs_matrix.T).astype(np.float32))
        expected = np.argmax(action_matrix, axis=1)[base] if discrete else base @ action_matrix.T
        worst = max(worst, float(np.abs(moved - expected).max()) / scale)
    return worst


def verify(
    model: BaseAlgorithm,
    path: str | Path,
    kind: str,
    *,
    n: int = 256,
    seed: int = 0,
    group: AnyGroup | None = None,
    tolerance: float = 1e-5,
) -> dict[str, float]:
    """
    Check an exported actor on ``n`` random observations (and a batch of 1): its actions against
    ``model.predict(obs, deterministic=True)``, and, for an equivariant model (or with ``group``), its equivariance.

    :param model: The model it was exported from
    :param path: The exported file
    :param kind: ``torchscript`` or ``onnx``
    :param n: Observations
    :param seed: Seed of the observations
    :param group: The group to check (default: an equivariant policy's own; plain models are not checked)
    :param tolerance: Largest difference allowed, relative to the largest action
    :return: ``predict_error`` and ``equivariance_error`` (relative; ``nan`` when not checked)
    """
    obs = _observations(model, n, seed)
    expected = model.predict(obs, deterministic=True)[0]
    act = _loaded(Path(path), kind)
    got, one = act(obs), act(obs[:1])
    scale = max(float(np.abs(expected).max()), 1.0)
    errors = {
        "predict_error": max(float(np.abs(got - expected).max()), float(np.abs(one - expected[:1]).max())) / scale,
        "equivariance_error": float("nan"),
    }
    group = group if group is not None else getattr(model.policy, "group_spec", None)
    if group is not None:
        errors["equivariance_error"] = _group_errors(
            resolve_group(group), obs, act, isinstance(model.action_space, spaces.Discrete)
        )
    bad = {k: v for k, v in errors.items() if v > tolerance}
    if bad:
        raise ValueError(f"the exported {kind} actor at {path} is off by {bad} (tolerance {tolerance:g}); it was not kept")
    return errors


def export_actor(model: BaseAlgorithm, path: str | Path, kind: str = "onnx", opset: int = 17, check: bool = True) -> dict:
    """
    Export the deterministic actor of a model to TorchScript (``torch.jit.trace``) or ONNX (the TorchScript-based
    exporter: the graphs of equivariant SAC/TQC actors split one fused mean / log-std output, which the
    ``torch.export``-based exporter does not export validly), with a dynamic batch axis. With ``check``, the file is
    verified (``verify``) before it replaces ``path``: a failed check leaves nothing behind.

    :param model: An SB3 model
    :param path: Where to write (``.pt`` / ``.onnx``)
    :param kind: ``torchscript`` or ``onnx``
    :param opset: ONNX opset
    :param check: Verify against ``predict`` and, for equivariant models, equivariance
    :return: The errors ``verify`` measured (empty without ``check``)
    """
    if kind not in FORMATS:
        raise ValueError(f"unknown export format {kind!r}; choose among {', '.join(FORMATS)}")
    if kind == "onnx":
        require_extras("ONNX export", "export")
    actor = DeterministicActor(model)
    example = th.as_tensor(_observations(model, 4, seed=1))
    errors: dict[str, float] = {}
    with atomic_path(path) as partial, th.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", category=th.jit.TracerWarning)
        if kind == "torchscript":
            th.jit.trace(actor, example).save(str(partial))
        else:
            th.onnx.export(
                actor,
                (example,),
                str(partial),
                input_names=["observation"],
                output_names=["action"],
                dynamic_axes={"observation": {0: "batch"}, "action": {0: "batch"}},
                opset_version=opset,
                dynamo=False,
            )
        if check:
            errors = verify(model, partial, kind)
    return errors

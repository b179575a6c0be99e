"""
Deployment: the deterministic actor of an SB3 model (equivariant or plain; PPO, A2C, TRPO, TD3, DDPG, SAC, TQC, ARS,
and the greedy policy of DQN and QR-DQN) as a TorchScript or ONNX graph from observations to the actions
``model.predict(obs, deterministic=True)`` returns, with a dynamic batch axis, checked against ``predict`` and for
equivariance before it is written; a recurrent policy (RecurrentPPO) as one step, with its LSTM state as input and
output (``sb3_equivariant.export_recurrent``).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import BasePolicy
from torch import nn

from sb3_equivariant.algorithms import EXPORT_FORMATS, EXPORT_SUFFIXES, algorithm_of, get_algorithm
from sb3_equivariant.errors import UserError
from sb3_equivariant.extras import require_extras
from sb3_equivariant.files import atomic_path
from sb3_equivariant.groups import Symmetry, resolve_group
from sb3_equivariant.metrics import measured_elements
from sb3_equivariant.nn import ResidualPathway, set_weight_cache

#: Largest difference ``export_actor`` allows, relative to the largest action
TOLERANCE = 1e-5


class DeterministicActor(nn.Module):
    """
    Observations to the actions ``model.predict(obs, deterministic=True)`` returns: the most likely ``Discrete``
    action (for DQN and QR-DQN the greedy one: the first of the largest Q-values), or the ``Box`` action (the
    Gaussian mean clipped to the bounds for PPO and A2C; the squashed action rescaled to the bounds for TD3, DDPG,
    SAC and TQC).

    :param model: The SB3 model
    """

    low: th.Tensor
    high: th.Tensor

    def __init__(self, model: BaseAlgorithm) -> None:
        super().__init__()
        algorithm = algorithm_of(model)
        algorithm.require_export()
        self.policy = self._own_policy(model)  # the model is left as it is
        self.policy.to("cpu").set_training_mode(False)
        self.policy.requires_grad_(False)  # an exported graph's outputs carry no autograd history
        set_weight_cache(self.policy, False)  # the graph assembles the weights from the coefficients (folded in ONNX)
        self.on_policy = algorithm.on_policy
        space = model.action_space
        self.discrete = isinstance(space, spaces.Discrete)
        if not self.discrete:
            assert isinstance(space, spaces.Box), f"only Discrete and Box actions are exported, not {space}"
            self.register_buffer("low", th.as_tensor(space.low, dtype=th.float32))
            self.register_buffer("high", th.as_tensor(space.high, dtype=th.float32))

    @staticmethod
    def _own_policy(model: BaseAlgorithm) -> BasePolicy:
        """A policy of the actor's own: rebuilt from the model's constructor parameters, with its weights."""
        policy = type(model.policy)(**model.policy._get_constructor_parameters())
        policy.load_state_dict(model.policy.state_dict())
        return policy

    def forward(self, observation: th.Tensor) -> th.Tensor:
        if self.on_policy:
            actions = self.policy(observation, deterministic=True)[0]
        else:  # an actor's action (squashed into [-1, 1] or not), or a Q-learning policy's greedy action
            actions = self.policy._predict(observation, deterministic=True)
        if self.discrete:
            return actions
        if self.policy.squash_output:
            return self.low + 0.5 * (actions + 1.0) * (self.high - self.low)
        return th.maximum(th.minimum(actions, self.high), self.low)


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


def _loaded(path: Path, export_format: str) -> Callable[[np.ndarray], np.ndarray]:
    """The exported graph, loaded once, as a function of a batch of observations."""
    if export_format == "torchscript":
        graph = th.jit.load(str(path))

        def run(obs: np.ndarray) -> np.ndarray:
            with th.no_grad():
                return graph(th.as_tensor(obs)).numpy()

        return run
    require_extras("checking an ONNX export", "export")
    import onnxruntime

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return lambda obs: session.run(None, {"observation": obs})[0]


def _group_errors(group: Symmetry, obs: np.ndarray, act, discrete: bool) -> float:
    """
    Largest ``|a(F_g s) - G_g a(s)|`` over the group (a continuous one's at random angles, see
    ``measured_elements``), relative to the largest action.
    """
    base = act(obs)
    scale = max(float(np.abs(base).max()), 1.0)
    worst = 0.0
    for move, action_matrix, _ in measured_elements(group):
        moved = act(move(obs))
        expected = np.argmax(action_matrix, axis=1)[base] if discrete else base @ action_matrix.T
        worst = max(worst, float(np.abs(moved - expected).max()) / scale)
    return worst


def _relaxed(model: BaseAlgorithm) -> bool:
    """Whether the policy is relaxed (``RelaxedEquivMlpPolicy``): equivariant plus a free pathway, not exact by design."""
    return any(isinstance(m, ResidualPathway) for m in model.policy.modules())


def _measure(
    model: BaseAlgorithm, path: Path, export_format: str, *, n: int, seed: int, group: Symmetry | None
) -> dict[str, float]:
    """``verify``'s errors of an exported file, unchecked."""
    obs = _observations(model, n, seed)
    expected = model.predict(obs, deterministic=True)[0]
    act = _loaded(path, export_format)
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
    return errors


def _off(model: BaseAlgorithm, errors: dict[str, float], tolerance: float, group: Symmetry | None) -> dict[str, float]:
    """The errors over ``tolerance`` that count: a relaxed policy's own equivariance error is measured, not checked."""
    checked = {k: v for k, v in errors.items() if not (k == "equivariance_error" and group is None and _relaxed(model))}
    return {k: v for k, v in checked.items() if v > tolerance}


def verify(
    model: BaseAlgorithm,
    path: str | Path,
    export_format: str,
    *,
    n: int = 256,
    seed: int = 0,
    group: Symmetry | None = None,
    tolerance: float = TOLERANCE,
) -> dict[str, float]:
    """
    Check an exported actor on ``n`` random observations (and a batch of 1): its actions against
    ``model.predict(obs, deterministic=True)``, and, for an equivariant model (or with ``group``), its equivariance.
    A relaxed policy (``RelaxedEquivMlpPolicy``) is not exact by design: its equivariance error is measured and
    returned, and checked only against a ``group`` given here.

    :param model: The model it was exported from
    :param path: The exported file
    :param export_format: ``torchscript`` or ``onnx``
    :param n: Observations
    :param seed: Seed of the observations
    :param group: The group to check (default: an equivariant policy's own; plain models are not checked)
    :param tolerance: Largest difference allowed, relative to the largest action
    :return: ``predict_error`` and ``equivariance_error`` (relative; ``nan`` when not measured)
    """
    from sb3_equivariant import export_recurrent

    recurrent = algorithm_of(model).exports == "recurrent"
    errors = (export_recurrent.measure if recurrent else _measure)(
        model, Path(path), export_format, n=n, seed=seed, group=group
    )
    bad = _off(model, errors, tolerance, group)
    if bad:
        raise ValueError(f"the exported {export_format} actor at {path} is off by {bad} (tolerance {tolerance:g})")
    return errors


def export_actor(
    model: BaseAlgorithm, path: str | Path, export_format: str = "onnx", opset: int = 17, check: bool = True
) -> dict:
    """
    Export the deterministic actor of a model to TorchScript (``torch.jit.trace``) or ONNX (the TorchScript-based
    exporter: the graphs of equivariant SAC/TQC actors split one fused mean / log-std output, which the
    ``torch.export``-based exporter does not export validly), with a dynamic batch axis. With ``check``, the file is
    verified (``verify``) before it replaces ``path``: a failed check leaves nothing behind (and ``path`` as it was).
    A relaxed policy's equivariance error is measured and returned, not checked (see ``verify``).

    :param model: An SB3 model
    :param path: Where to write (``.pt`` / ``.onnx``)
    :param export_format: ``torchscript`` or ``onnx``
    :param opset: ONNX opset
    :param check: Verify against ``predict`` and, for equivariant models, equivariance
    :return: The errors ``verify`` measured (empty without ``check``)
    """
    if export_format not in EXPORT_FORMATS:
        raise ValueError(f"unknown export format {export_format!r}; choose among {', '.join(EXPORT_FORMATS)}")
    if export_format == "onnx":
        require_extras("ONNX export", "export")
    from sb3_equivariant import export_recurrent

    recurrent = algorithm_of(model).exports == "recurrent"
    actor = export_recurrent.RecurrentActor(model) if recurrent else DeterministicActor(model)
    example = export_recurrent.example_inputs(model) if recurrent else (th.as_tensor(_observations(model, 4, seed=1)),)
    inputs, outputs = (export_recurrent.INPUTS, export_recurrent.OUTPUTS) if recurrent else (["observation"], ["action"])
    axes = export_recurrent.BATCH_AXES if recurrent else {"observation": 0, "action": 0}
    errors: dict[str, float] = {}
    with atomic_path(path) as partial, th.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", category=th.jit.TracerWarning)
        # an LSTM's states are inputs of the recurrent graph, which is what this warning asks for
        warnings.filterwarnings("ignore", message="Exporting a model to ONNX with a batch_size other than 1")
        if export_format == "torchscript":
            th.jit.trace(actor, example).save(str(partial))
        else:
            th.onnx.export(
                actor,
                example,
                str(partial),
                input_names=inputs,
                output_names=outputs,
                dynamic_axes={name: {axis: "batch"} for name, axis in axes.items()},
                opset_version=opset,
                dynamo=False,
            )
        if check:
            measure = export_recurrent.measure if recurrent else _measure
            errors = measure(model, partial, export_format, n=256, seed=0, group=None)
            bad = _off(model, errors, TOLERANCE, None)
            if bad:
                kept = f"{path} was left as it was" if Path(path).exists() else "nothing was written"
                raise ValueError(
                    f"the {export_format} actor exported for {path} is off by {bad} (tolerance {TOLERANCE:g}): {kept}"
                )
    return errors


#: The suffix of an exported file, by format
def load_model(path: Path, algo: str) -> BaseAlgorithm:
    """
    A saved SB3 model of ``algo`` on the CPU; ``UserError`` naming the file if it is missing or not such a model.
    SB3's ``load`` unpickles parts of the file: give trusted files only.

    :param path: The ``.zip`` file
    :param algo: One of ``sb3_equivariant.algorithms.exported_algorithms()``
    """
    algorithm = get_algorithm(algo)
    algorithm.require_export()
    if not path.is_file():
        raise UserError(f"no model file {path}")
    cls = algorithm.algorithm_class()
    try:
        model = cls.load(path, device="cpu")
    except Exception as error:  # a file of another algorithm, or not a model: whatever SB3 raises, it is one message
        raise UserError(
            f"{path} is not a {algorithm.class_name} model ({type(error).__name__}: {' '.join(str(error).split())[:200]}); "
            "pass the --algo it was trained with"
        ) from None
    exported = isinstance(model.action_space, (spaces.Box, spaces.Discrete))
    if not isinstance(model.observation_space, spaces.Box) or not exported:
        raise UserError(
            f"{path} acts on {model.observation_space} with {model.action_space}: only Box observations and Box or "
            "Discrete actions are exported"
        )
    return model


def _check_output(model_path: Path, out: Path, export_format: str, overwrite: bool) -> None:
    """``UserError`` if the export may not write ``out``: the model itself, a folder, or a file without ``overwrite``."""
    if out.resolve() == model_path.resolve():
        raise UserError(f"the output {out} is the model file: choose another --out")
    if out.is_dir():
        raise UserError(
            f"{out} is a folder: --out names the file to write (e.g. {out / model_path.stem}{EXPORT_SUFFIXES[export_format]})"
        )
    if out.exists() and not overwrite:
        raise UserError(f"{out} exists: nothing was changed; --overwrite replaces it, or choose another --out")


def export_model(
    model_path: str | Path, algo: str, export_format: str, out: str | Path | None = None, *, overwrite: bool = False
) -> tuple[Path, dict[str, float]]:
    """
    Export the deterministic actor of a saved model (``export_actor``), by default beside it with the format's suffix
    (``model.zip`` to ``model.onnx`` or ``model.pt``). An existing file is replaced only with ``overwrite``.

    :param model_path: The saved model (trusted: SB3's ``load`` unpickles parts of it)
    :param algo: Its algorithm, one of ``sb3_equivariant.algorithms.exported_algorithms()``
    :param export_format: ``torchscript`` or ``onnx``
    :param out: Where to write (default: beside the model)
    :param overwrite: Replace an existing file at ``out``
    :return: The file written and the errors ``verify`` measured
    """
    if export_format not in EXPORT_FORMATS:
        raise UserError(f"unknown export format {export_format!r}; choose among {', '.join(EXPORT_FORMATS)}")
    model_path = Path(model_path)
    target = Path(out) if out is not None else model_path.with_suffix(EXPORT_SUFFIXES[export_format])
    if not model_path.is_file():
        raise UserError(f"no model file {model_path}")
    _check_output(model_path, target, export_format, overwrite)
    if export_format == "onnx":
        require_extras("ONNX export", "export")
    return target, export_actor(load_model(model_path, algo), target, export_format)


def describe(path: Path, export_format: str, errors: dict[str, float]) -> str:
    """One line on an export: the file, and the errors ``verify`` measured."""
    equivariance = errors.get("equivariance_error", float("nan"))
    line = f"wrote the {export_format} actor to {path}: predict error {errors.get('predict_error', float('nan')):.1e}"
    if np.isnan(equivariance):
        return line + " (a plain policy: equivariance not measured)"
    # an exact policy's export is refused beyond the tolerance: what is beyond it is a relaxed policy's
    relaxed = " (relaxed: not exact by design)" if equivariance > TOLERANCE else ""
    return line + f", equivariance error {equivariance:.1e}{relaxed}"

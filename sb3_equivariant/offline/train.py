"""``dt-train`` and ``dt-eval``: train a (equivariant) Decision Transformer on a Minari dataset, evaluate it by rollouts."""

from __future__ import annotations

import contextlib
import json
import math
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import minari
import numpy as np
import torch as th
from torch.nn import functional as F

from sb3_equivariant.errors import UserError, require_finite, require_positive
from sb3_equivariant.files import FolderBusyError, FolderLock, atomic_path, atomic_write
from sb3_equivariant.groups import GroupSpec, find_group, resolve_group
from sb3_equivariant.manifest import Manifest
from sb3_equivariant.offline.collect import load_episodes
from sb3_equivariant.offline.config import MODELS, DTChanges, DTSettings, as_changes
from sb3_equivariant.offline.envs import dataset_env, registered_env_id, spec_id, user_env
from sb3_equivariant.offline.model import DecisionTransformer
from sb3_equivariant.offline.windows import ActionScaler, StateNormalizer, TrajectoryWindows, left_pad

if TYPE_CHECKING:
    from torch.utils.tensorboard import SummaryWriter


def dt_group(model_type: str, env_id: str, observation_space: gym.Space, action_space: gym.Space) -> GroupSpec:
    """The trivial group (``dt``) or the env's registered group (``equiv-dt``)."""
    if model_type not in MODELS:
        raise UserError(f"unknown model {model_type!r}; expected one of {', '.join(MODELS)}")
    if model_type == "dt":
        discrete = isinstance(action_space, gym.spaces.Discrete)
        dims = (gym.spaces.flatdim(observation_space), gym.spaces.flatdim(action_space))  # a Discrete's: its n
        return GroupSpec.trivial_group(*dims, "discrete" if discrete else "box")
    group = resolve_group(env=env_id, who="equiv-dt", fix="Train the standard model (--model dt) instead", rotations=False)
    assert isinstance(group, GroupSpec)  # rotations=False refuses the others
    group.check_spaces(observation_space, action_space)
    return group


class DTAgent:
    """
    A Decision Transformer with what it needs to act: state normalisation, action scaling, return scale, context.

    :param model: The network
    :param env_id: Environment it acts in
    :param model_type: ``dt`` or ``equiv-dt``
    :param normalizer: State normalisation
    :param scaler: Action scaling
    :param context: K
    :param return_scale: Returns-to-go are divided by this
    :param target_return: The return to condition rollouts on
    :param dataset: The Minari dataset it was trained on (for normalised scores)
    :param trained: Gradient steps trained and asked for (``None``: not said, as in the first checkpoints)
    """

    def __init__(
        self,
        model: DecisionTransformer,
        env_id: str,
        model_type: str,
        *,
        normalizer: StateNormalizer,
        scaler: ActionScaler,
        context: int,
        return_scale: float,
        target_return: float,
        dataset: str,
        trained: tuple[int, int] | None = None,
    ) -> None:
        self.model, self.env_id, self.model_type = model, env_id, model_type
        self.normalizer, self.scaler = normalizer, scaler
        self.context, self.return_scale = context, return_scale
        self.target_return, self.dataset, self.trained = target_return, dataset, trained

    def save(self, path: Path) -> None:
        """Write a checkpoint atomically (a temporary file renamed into place)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        g = self.model.group
        checkpoint = {
            "env_id": self.env_id,
            "kind": self.model_type,  # the key of the first checkpoints, kept so that they load
            # tensors and plain values only: checkpoints are read with torch.load(weights_only=True)
            "group": {
                "obs": th.from_numpy(g.obs.matrices.copy()),
                "action": th.from_numpy(g.action.matrices.copy()),
                "type": g.action_type,
                "name": g.name,
            },
            "config": self.model.config(),
            "state_dict": self.model.state_dict(),
            "normalizer": {"mean": th.from_numpy(self.normalizer.mean), "std": th.from_numpy(self.normalizer.std)},
            "context": self.context,
            "return_scale": self.return_scale,
            "target_return": self.target_return,
            "dataset": self.dataset,
            "trained": list(self.trained) if self.trained is not None else None,
        }
        with atomic_path(path) as partial:
            th.save(checkpoint, partial)

    @classmethod
    def load(cls, path: Path, env: str | None = None) -> DTAgent:
        """
        Read a checkpoint written by ``save``.

        :param path: The checkpoint
        :param env: The env to act in, named by the user (default: the checkpoint's, if registered; see ``offline.envs``)
        """
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"no Decision Transformer checkpoint at {path}; train one with `sb3-equivariant dt-train`")
        try:
            # weights_only: a checkpoint holds tensors and plain values, and nothing in it is run (a pickle could be)
            with warnings.catch_warnings():  # torch warns of a pickle protocol it does not expect: refused below anyway
                warnings.simplefilter("ignore")
                checkpoint = th.load(path, map_location="cpu", weights_only=True)
            g = checkpoint["group"]
            group = GroupSpec(g["obs"].numpy(), g["action"].numpy(), g["type"], g["name"])
            model = DecisionTransformer(group, **checkpoint["config"])
            model.load_state_dict(checkpoint["state_dict"])
            normalizer = StateNormalizer(**{key: value.numpy() for key, value in checkpoint["normalizer"].items()})
            env_id = checkpoint["env_id"]
            model_type = checkpoint["kind"]
            fields = {key: checkpoint[key] for key in ("context", "return_scale", "target_return", "dataset")}
            trained = checkpoint.get("trained")
            fields["trained"] = (int(trained[0]), int(trained[1])) if trained is not None else None
        except Exception as error:  # whatever a damaged or foreign file raises, it is one message
            detail = (
                f": missing {error}" if isinstance(error, KeyError) else ""
            )  # torch's own text suggests weights_only=False
            raise UserError(
                f"{path} is not a Decision Transformer checkpoint written by dt-train ({type(error).__name__}{detail}); "
                "train one with `sb3-equivariant dt-train`"
            ) from None
        env_id = env if env is not None else registered_env_id(env_id, str(path))
        made = user_env(env_id)
        try:
            group.check_spaces(made.observation_space, made.action_space)
        except ValueError as error:
            raise UserError(f"{path} holds a model that cannot act in {env_id}: {error}") from None
        finally:
            made.close()
        return cls(model.eval(), env_id, model_type, normalizer=normalizer, scaler=ActionScaler(made.action_space), **fields)

    @th.no_grad()
    def evaluate(self, episodes: int, target_return: float, seed: int = 0, max_steps: int | None = None) -> np.ndarray:
        """
        Returns-to-go-conditioned rollouts: the context starts at ``target_return`` and each reward is subtracted.
        All episodes run side by side, one batched forward pass per step.

        :param episodes: Number of episodes
        :param target_return: Return to condition on
        :param seed: Seed of the first reset (then ``seed + 1``, ...)
        :param max_steps: Step limit (default: the env's time limit)
        :return: The episode returns
        """
        self.model.eval()
        envs = [gym.make(self.env_id) for _ in range(episodes)]
        obs = np.stack([env.reset(seed=seed + i)[0] for i, env in enumerate(envs)])
        spec = envs[0].spec
        limit = max_steps or (spec.max_episode_steps if spec is not None else None) or 1000
        act_shape = () if self.scaler.discrete else (self.model.action_dim,)
        run = _Rollouts.start(obs, limit, act_shape, self.scaler.discrete, target_return / self.return_scale)
        for t in range(limit):
            run.states[:, t] = self.normalizer(run.obs)
            idx = np.flatnonzero(run.alive)
            chosen = self._next_actions(run, idx, t)
            for j, i in enumerate(idx):
                run.actions[i, t] = chosen[j]
                run.record(i, t, envs[i].step(self.scaler.unscale(chosen[j])), self.return_scale)
            if not run.alive.any():
                break
        for env in envs:
            env.close()
        return run.returns

    def _next_actions(self, run: _Rollouts, idx: np.ndarray, t: int) -> np.ndarray:
        """The model's actions at step ``t`` of the episodes ``idx``, from their last ``context`` steps."""
        lo = max(0, t + 1 - self.context)
        steps = {
            "states": run.states[idx, lo : t + 1],
            "actions": run.actions[idx, lo : t + 1],
            "returns_to_go": run.rtg[idx, lo : t + 1],
            "timesteps": np.broadcast_to(np.arange(lo, t + 1), (len(idx), t + 1 - lo)),
        }
        batch = {k: th.as_tensor(v) for k, v in left_pad(steps, self.context, axis=1).items()}
        last = self.model(**batch)[:, -1].numpy()
        return last.argmax(-1) if self.scaler.discrete else last


@dataclass
class _Rollouts:
    """The episodes of an evaluation side by side: what the model has seen of each, its return, whether it runs on."""

    obs: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    rtg: np.ndarray
    returns: np.ndarray
    alive: np.ndarray

    @classmethod
    def start(cls, obs: np.ndarray, limit: int, act_shape: tuple[int, ...], discrete: bool, rtg: float) -> _Rollouts:
        """Episodes at their first observations ``obs``, conditioned on the (scaled) return-to-go ``rtg``."""
        episodes = len(obs)
        run = cls(
            obs=obs,
            states=np.zeros((episodes, limit, obs.shape[1]), np.float32),
            actions=np.zeros((episodes, limit, *act_shape), np.int64 if discrete else np.float32),
            rtg=np.zeros((episodes, limit, 1), np.float32),
            returns=np.zeros(episodes),
            alive=np.ones(episodes, dtype=bool),
        )
        run.rtg[:, 0, 0] = rtg
        return run

    def record(self, i: int | np.integer, t: int, transition: tuple, return_scale: float) -> None:
        """Episode ``i``'s step ``t`` (what ``env.step`` returned): its observation, return and return-to-go."""
        obs_i, reward, terminated, truncated, _ = transition
        self.obs[i] = obs_i
        self.returns[i] += float(reward)
        if t + 1 < self.rtg.shape[1]:
            self.rtg[i, t + 1, 0] = self.rtg[i, t, 0] - float(reward) / return_scale
        if terminated or truncated:
            self.alive[i] = False


def equivariance_error(agent: DTAgent, group: GroupSpec, batch: dict[str, th.Tensor]) -> float:
    """
    Mean over group elements of ``|pi(g tau) - g pi(tau)|`` (mean absolute, action probabilities for ``Discrete``),
    with every raw state and action of each window transformed by the same ``g``; state normalisation included.

    :param agent: Any Decision Transformer agent (its model's group need not be ``group``)
    :param group: The group to test
    :param batch: A batch of windows from ``TrajectoryWindows.sample`` (normalised with ``agent``'s statistics)
    """
    model, normalizer = agent.model, agent.normalizer
    model.eval()
    raw = batch["states"].numpy() * normalizer.std + normalizer.mean
    with th.no_grad():

        def predict(states, actions):
            out = model(states, actions, batch["returns_to_go"], batch["timesteps"], batch["mask"])
            return out.softmax(-1) if group.action_type == "discrete" else out

        base = predict(batch["states"], batch["actions"])
        real = batch["mask"].bool()
        errors = []
        for g in range(group.order):
            states = th.as_tensor(normalizer(group.transform_obs(g, raw)))
            actions = th.as_tensor(group.transform_action(g, batch["actions"].numpy()))
            if group.action_type == "discrete":
                expected = th.empty_like(base)
                expected[..., th.as_tensor(group.action_permutations()[g])] = base
            else:
                expected = th.as_tensor(group.transform_action(g, base.numpy()))
            errors.append(float((predict(states, actions) - expected).abs()[real].mean()))
    return float(np.mean(errors))


def _loss(prediction: th.Tensor, actions: th.Tensor, mask: th.Tensor, discrete: bool) -> th.Tensor:
    real = mask.bool()
    if discrete:
        return F.cross_entropy(prediction[real], actions[real].long())
    return F.mse_loss(prediction[real], actions[real])


def _train_step(
    model: DecisionTransformer,
    windows: TrajectoryWindows,
    settings: DTSettings,
    *,
    optimizer: th.optim.Optimizer,
    scheduler: th.optim.lr_scheduler.LRScheduler,
    rng: np.random.Generator,
) -> float:
    """One gradient step on a batch of windows (clipped gradients); the loss."""
    model.train()
    batch = windows.sample(settings.batch_size, rng)
    prediction = model(batch["states"], batch["actions"], batch["returns_to_go"], batch["timesteps"], batch["mask"])
    loss = _loss(prediction, batch["actions"], batch["mask"], windows.scaler.discrete)
    optimizer.zero_grad()
    loss.backward()
    th.nn.utils.clip_grad_norm_(model.parameters(), settings.grad_clip)
    optimizer.step()
    scheduler.step()
    return loss.item()


def _log_evaluation(
    writer: SummaryWriter, result: dict, step: int, *, mean_loss: float, returns: np.ndarray, score: float, error: float | None
) -> None:
    """An evaluation into TensorBoard, the result and stdout (``error``: the policy's equivariance error, if measured)."""
    writer.add_scalar("train/loss", mean_loss, step)
    writer.add_scalar("eval/mean_return", float(returns.mean()), step)
    writer.add_scalar("eval/normalized_score", score, step)
    result["eval_timesteps"].append(step)
    result["eval_returns"].append(float(returns.mean()))
    result["eval_normalized_scores"].append(score)
    result["losses"].append(mean_loss)
    if error is not None:
        writer.add_scalar("equivariance/policy", error, step)
        result["equivariance"]["timestep"].append(step)
        result["equivariance"]["policy"].append(error)
    writer.flush()
    print(f"step {step}: loss {mean_loss:.4f}, evaluation return {returns.mean():.1f} (score {score:.2f})", flush=True)


def _new_agent(
    group: GroupSpec,
    windows: TrajectoryWindows,
    settings: DTSettings,
    *,
    env_id: str,
    model_type: str,
    target_return: float,
    dataset: str,
) -> DTAgent:
    """A Decision Transformer of ``group`` with the settings' architecture, for the states and actions of ``windows``."""
    architecture = {"hidden": settings.hidden, "n_layers": settings.n_layers, "n_heads": settings.n_heads}
    return DTAgent(
        DecisionTransformer(group, **architecture, dropout=settings.dropout, max_timestep=settings.max_timestep),
        env_id,
        model_type,
        normalizer=windows.normalizer,
        scaler=windows.scaler,
        context=settings.context,
        return_scale=float(settings.return_scale),
        target_return=target_return,
        dataset=dataset,
    )


#: The command whose model folders ``dt_train`` writes, and what they are called in messages
DT_TRAIN, MODEL_FOLDER = "dt-train", "the model folder"


def _check_model_folder(out: Path, overwrite: bool) -> Manifest:
    """
    The manifest of ``out`` if ``dt_train`` may write it: missing, empty, or a model folder of its own that holds no
    model yet or ``overwrite`` is given; ``UserError`` otherwise (nothing is created or changed).
    """
    manifest = Manifest.claim(out, (DT_TRAIN,), MODEL_FOLDER)
    if manifest.written() and not overwrite:
        raise UserError(
            f"{MODEL_FOLDER} {out} holds what dt-train wrote before (model.pt, result.json, tb/): nothing was changed; "
            "--overwrite replaces it, or choose another --out"
        )
    return manifest


@contextlib.contextmanager
def _model_folder(out: Path, overwrite: bool) -> Iterator[Manifest]:
    """``out`` for one ``dt_train``, locked: what it wrote before deleted (``overwrite``), what it writes announced."""
    try:
        lock = FolderLock(out, MODEL_FOLDER).acquire()
    except FolderBusyError as error:
        raise UserError(str(error)) from None
    except OSError as error:
        raise UserError(f"{MODEL_FOLDER} {out} cannot be written: {error.strerror}") from None
    try:
        manifest = _check_model_folder(out, overwrite)  # again, now that no other process writes it
        if manifest.written():
            manifest.restart()
        manifest.open_folder(out / "tb")  # TensorBoard names its event files
        manifest.add(out / "model.pt", out / "result.json")
        try:
            yield manifest
        finally:
            manifest.close_folder(out / "tb")
    finally:
        lock.release()


def dt_train(
    dataset: str,
    model_type: str,
    steps: int,
    seed: int,
    out: Path,
    *,
    conf: Path | None = None,
    overwrite: bool = False,
    env: str | None = None,
    changes: DTChanges | None = None,
    **values: Any,
) -> dict:
    """
    Train a Decision Transformer on a local Minari dataset, evaluating every ``eval_freq`` gradient steps; writes
    TensorBoard logs, ``model.pt`` (the latest checkpoint) and ``result.json`` (evaluation returns per gradient step,
    in the format ``compare`` aggregates) to ``out``.

    :param dataset: Minari dataset id
    :param model_type: ``dt`` or ``equiv-dt``
    :param steps: Gradient steps
    :param seed: Seed (initialisation, batches, evaluation resets)
    :param out: Output folder: missing, empty, or one that dt-train made (``overwrite`` to replace its model)
    :param conf: DT YAML file (default: the package's ``hyperparams/dt.yml``)
    :param overwrite: Delete what dt-train wrote into ``out`` before (never anything else)
    :param env: The env to evaluate in, named by the user (default: the dataset's, if registered; see ``offline.envs``)
    :param changes: Settings replacing the YAML entry's (the command line's ``DTChanges``)
    :param values: Or the same as keyword arguments (``hidden=32``; ``None`` keeps the YAML entry's)
    :return: The result
    """
    changes = as_changes(changes, values)
    require_positive(steps=steps)
    out = Path(out)
    _check_model_folder(out, overwrite)
    data, episodes = load_episodes(dataset)
    made = dataset_env(data, dataset, env)
    env_id = spec_id(made)
    settings = DTSettings.for_env(env_id, conf, changes)
    group = dt_group(model_type, env_id, made.observation_space, made.action_space)
    made.close()
    th.manual_seed(seed)
    windows = TrajectoryWindows(episodes, group, made.action_space, settings.context, float(settings.return_scale))
    target_return = float(settings.target_return or max(float(e.rewards.sum()) for e in episodes))
    agent = _new_agent(
        group, windows, settings, env_id=env_id, model_type=model_type, target_return=target_return, dataset=dataset
    )
    test_group = measured_group(env_id)
    with _model_folder(out, overwrite):
        return _train(agent, windows, settings, data=data, steps=steps, seed=seed, test_group=test_group, out=out)


def measured_group(env_id: str) -> GroupSpec | None:
    """
    The finite group registered for an env, if any (``NAME+clock`` too: ``NAME``'s group with a gait clock):
    ``dt-train`` measures every model's equivariance error to it (how far the standard DT is from equivariance, and
    that the equivariant one is exact).

    :param env_id: Registry name (usually the env id)
    """
    registered = find_group(env_id)
    return registered if isinstance(registered, GroupSpec) else None


def _train(
    agent: DTAgent,
    windows: TrajectoryWindows,
    settings: DTSettings,
    *,
    data,
    steps: int,
    seed: int,
    test_group: GroupSpec | None,
    out: Path,
) -> dict:
    """``dt_train``'s gradient steps and evaluations, logged to ``out/tb``; the latest model and the result in ``out``."""
    from torch.utils.tensorboard import SummaryWriter

    model, rng = agent.model, np.random.default_rng(seed)
    probe = windows.sample(64, np.random.default_rng(seed + 1))
    optimizer = th.optim.AdamW(model.parameters(), lr=settings.learning_rate, weight_decay=settings.weight_decay)
    warmup = max(settings.warmup_steps, 1)
    scheduler = th.optim.lr_scheduler.LambdaLR(optimizer, lambda step: min((step + 1) / warmup, 1.0))
    writer = SummaryWriter(str(out / "tb"))
    result = {
        "arm": agent.model_type,
        "seed": seed,
        "dataset": agent.dataset,
        "settings": settings.to_dict(),
        "target_return": agent.target_return,
        "eval_timesteps": [],
        "eval_returns": [],
        "eval_normalized_scores": [],
        "losses": [],
        "episodes": {},
        "equivariance": {"timestep": [], "policy": []},
    }
    start = time.perf_counter()
    losses = []
    eval_freq = settings.eval_freq
    for step in range(1, steps + 1):
        losses.append(_train_step(model, windows, settings, optimizer=optimizer, scheduler=scheduler, rng=rng))
        if not math.isfinite(losses[-1]):
            raise FloatingPointError(f"the training loss became {losses[-1]} at step {step}; lower learning_rate")
        if step % eval_freq == 0 or step == steps:
            returns = agent.evaluate(settings.eval_episodes, agent.target_return, seed=seed * 1000 + step)
            score = float(np.mean(minari.get_normalized_score(data, returns)))
            error = None if test_group is None else equivariance_error(agent, test_group, probe)
            mean_loss = float(np.mean(losses[-eval_freq:]))
            _log_evaluation(writer, result, step, mean_loss=mean_loss, returns=returns, score=score, error=error)
            agent.trained = (step, steps)
            agent.save(out / "model.pt")
    writer.close()
    result["wall_time"] = time.perf_counter() - start
    atomic_write(out / "result.json", json.dumps(result))
    return result


def dt_eval(
    checkpoint: Path, *, episodes: int = 10, target_return: float | None = None, seed: int = 0, env: str | None = None
) -> np.ndarray:
    """
    Evaluate a checkpoint by returns-to-go-conditioned rollouts; prints the mean return and Minari's normalised score.

    :param checkpoint: ``model.pt`` from ``dt-train``
    :param episodes: Number of episodes
    :param target_return: Return to condition on (default: the one it was trained with)
    :param seed: Seed of the first reset
    :param env: The env to evaluate in, named by the user (default: the checkpoint's, if registered)
    :return: The episode returns
    """
    require_positive(episodes=episodes)
    require_finite(target_return=target_return)
    agent = DTAgent.load(checkpoint, env)
    target = agent.target_return if target_return is None else target_return
    returns = agent.evaluate(episodes, target, seed)
    line = f"{agent.model_type} on {agent.env_id}, target return {target:g}: "
    line += f"mean return {returns.mean():.1f} +- {returns.std():.1f}"
    try:
        data = minari.load_dataset(agent.dataset)
        line += f", normalised score {float(np.mean(minari.get_normalized_score(data, returns))):.3f}"
    except (FileNotFoundError, ValueError, KeyError):  # the dataset is not on this machine, or has no reference scores
        pass
    print(line + f" ({episodes} episodes)")
    if agent.trained is not None and agent.trained[0] < agent.trained[1]:
        print(f"{checkpoint} is of gradient step {agent.trained[0]} of {agent.trained[1]}: its training was stopped")
    return returns

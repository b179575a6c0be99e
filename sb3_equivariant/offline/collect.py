"""
``collect``: record episodes of SB3 agents (expert, medium, random, medium-expert) into Minari datasets on local
disk, atomically; ``load_episodes`` reads them back with clear errors.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import io
import os
import shutil
import tempfile
import warnings
from collections.abc import Callable, Iterator
from dataclasses import KW_ONLY, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import minari
import numpy as np
from minari.data_collector.episode_buffer import EpisodeBuffer
from minari.dataset.minari_dataset import parse_dataset_id
from minari.namespace import create_namespace, list_local_namespaces
from minari.storage.datasets_root_dir import get_dataset_path
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import EvalCallback, StopTrainingOnRewardThreshold
from stable_baselines3.common.monitor import Monitor

from sb3_equivariant.errors import UserError, require_positive
from sb3_equivariant.files import FolderLock, atomic_path
from sb3_equivariant.offline.config import QUALITIES
from sb3_equivariant.offline.windows import Episode

Policy = Callable[[np.ndarray], np.ndarray]


def check_dataset_id(name: str) -> None:
    """
    ``UserError`` unless ``name`` is a Minari dataset id.

    :param name: Minari dataset id, ``(namespace/)name-vN``
    """
    try:
        parse_dataset_id(name)
    except ValueError as error:  # Minari's message names the expected form
        raise UserError(str(error)) from None
    except TypeError:  # a name without -vN
        raise UserError(f"{name!r} is not a Minari dataset id: write (namespace/)name-vN, e.g. test/cartpole-v0") from None


def check_new_dataset(name: str) -> Path:
    """
    Fail early (before any training) if ``name`` is malformed or already taken; return where it will live.

    :param name: Minari dataset id, ``(namespace/)name-vN``
    """
    check_dataset_id(name)
    target = get_dataset_path(name)
    if target.exists():
        raise FileExistsError(
            f"a Minari dataset {name!r} already exists at {target}: choose another name (e.g. bump the -vN version) "
            f"or delete it first with `minari delete {name}`"
        )
    return target


def train_agent(
    algo: str,
    env_id: str,
    *,
    timesteps: int,
    seed: int,
    log_dir: Path,
    threshold: float | None = None,
    policy: str = "MlpPolicy",
    eval_freq: int = 2000,
    conf: Path | None = None,
) -> BaseAlgorithm:
    """
    Train an agent with rl_zoo3's ``ExperimentManager`` and the package's (or ``conf``'s) YAML entry, with ``policy``
    in place of the entry's. With ``threshold``, training stops at the first deterministic evaluation (10 episodes)
    whose mean return reaches it (the expert); without, after ``timesteps`` (the medium agent).

    :param algo: rl_zoo3 algorithm name
    :param env_id: Environment id
    :param timesteps: Interaction budget
    :param seed: Training seed
    :param log_dir: rl_zoo3 log folder (a scratch directory)
    :param threshold: Evaluation return at which to stop
    :param policy: Policy of the agent
    :param eval_freq: Environment steps between evaluations
    :param conf: rl-zoo YAML file
    """
    from rl_zoo3.exp_manager import ExperimentManager

    from sb3_equivariant.experiments.entries import default_conf

    manager = ExperimentManager(
        argparse.Namespace(algo=algo, env=env_id, seed=seed),
        algo,
        env_id,
        str(log_dir),
        n_timesteps=timesteps,
        eval_freq=-1,
        hyperparams={"policy": policy},
        seed=seed,
        config=str(conf or default_conf(algo)),
        verbose=0,
    )
    with contextlib.redirect_stdout(io.StringIO()):  # rl_zoo3 prints its hyperparameters and paths
        setup = manager.setup_experiment()
    if setup is None:  # rl_zoo3 gives no model when it optimises hyperparameters, which this does not ask for
        raise RuntimeError(f"rl_zoo3 set up no {algo} model for {env_id}")
    model, _ = setup
    callbacks = list(manager.callbacks)
    if threshold is not None:
        stop = StopTrainingOnRewardThreshold(threshold, verbose=0)
        eval_env = Monitor(gym.make(env_id))
        eval_env.reset(seed=seed + 10_000)
        callbacks.append(
            EvalCallback(
                eval_env, callback_on_new_best=stop, n_eval_episodes=10, eval_freq=max(eval_freq // model.n_envs, 1), verbose=0
            )
        )
    model.learn(timesteps, callback=callbacks)
    return model


def agent_policy(model: BaseAlgorithm, deterministic: bool = False) -> Policy:
    """An SB3 model as a function from one observation to one action."""
    return lambda obs: model.predict(obs, deterministic=deterministic)[0]


def random_policy(action_space: gym.Space, seed: int) -> Policy:
    """Uniformly random actions, reproducible from ``seed``."""
    space = copy.deepcopy(action_space)
    space.seed(seed)
    return lambda obs: space.sample()


def record(env_id: str, policy: Policy, episodes: int, seed: int, start_id: int = 0) -> list[EpisodeBuffer]:
    """
    Run ``policy`` for ``episodes`` episodes, seeding the resets ``seed, seed + 1, ...``.

    :param env_id: Environment id
    :param policy: Observation to action
    :param episodes: Number of episodes
    :param seed: Seed of the first reset
    :param start_id: Episode id of the first episode
    """
    env = gym.make(env_id)
    buffers = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        observations, actions, rewards, terminations, truncations = [obs], [], [], [], []
        while True:
            action = policy(obs)
            obs, reward, terminated, truncated, _ = env.step(action)
            observations.append(obs)
            actions.append(action)
            rewards.append(float(reward))
            terminations.append(bool(terminated))
            truncations.append(bool(truncated))
            if terminated or truncated:
                break
        episode = EpisodeBuffer(
            id=start_id + i,
            seed=seed + i,
            observations=np.asarray(observations),
            actions=np.asarray(actions),
            rewards=rewards,
            terminations=terminations,
            truncations=truncations,
        )
        buffers.append(episode)
    env.close()
    return buffers


def mean_return(buffers: list[EpisodeBuffer]) -> float:
    return float(np.mean([sum(b.rewards) for b in buffers]))


@contextlib.contextmanager
def _datasets_root(path: Path) -> Iterator[None]:
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield
    finally:
        if old is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def write_dataset(name: str, buffers: list[EpisodeBuffer], env_id: str, **metadata) -> Path:
    """
    Write a Minari dataset atomically: it is built in a hidden staging folder of the datasets root and moved into
    place in one rename once complete, so a failure or interruption leaves no dataset behind. Writers take turns
    (a lock on the datasets root), so a staging folder found by the next writer was left by one that was killed, and
    is removed.

    :param name: Minari dataset id
    :param buffers: The episodes
    :param env_id: Environment id (collection and evaluation)
    :param metadata: ``minari.create_dataset_from_buffers`` keyword arguments (``algorithm_name``, scores, ...)
    """
    target = check_new_dataset(name)
    root = Path(get_dataset_path())
    with FolderLock(root, "the Minari datasets folder").acquire(wait=True):
        for stale in root.glob(".staging-*"):
            shutil.rmtree(stale, ignore_errors=True)
        staging = Path(tempfile.mkdtemp(prefix=".staging-", dir=root))
        try:
            with _datasets_root(staging), warnings.catch_warnings():
                warnings.filterwarnings("ignore", message=".*(code_permalink|author_email).*")
                minari.create_dataset_from_buffers(name, buffers, env=env_id, eval_env=env_id, **metadata)
            namespace = parse_dataset_id(name)[0]
            if namespace is not None and namespace not in list_local_namespaces():
                create_namespace(namespace)
            target.parent.mkdir(parents=True, exist_ok=True)
            os.rename(staging / name, target)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    return target


def load_episodes(name: str) -> tuple[minari.MinariDataset, list[Episode]]:
    """
    A local Minari dataset and its episodes, with one clear error if it is missing or unreadable.

    :param name: Minari dataset id
    """
    path = get_dataset_path(name)
    if not (path / "data").exists():
        local = ", ".join(minari.list_local_datasets()) or "none"
        raise FileNotFoundError(
            f"no Minari dataset {name!r} at {path} (local datasets: {local}); create it with "
            f"`sb3-equivariant collect --env ENV --algo ALGO --quality QUALITY --episodes N --name {name}`"
        )
    try:
        dataset = minari.load_dataset(name)
        episodes = [
            Episode(np.asarray(e.observations)[:-1], np.asarray(e.actions), np.asarray(e.rewards, dtype=np.float64))
            for e in dataset.iterate_episodes()
        ]
    except Exception as error:  # h5py/json/KeyError...: the files are damaged or not a Minari dataset
        raise UserError(
            f"the Minari dataset {name!r} at {path} is unreadable ({type(error).__name__}: {error}); delete it "
            f"(`minari delete {name}`) and collect it again"
        ) from error
    if not episodes:
        raise UserError(f"the Minari dataset {name!r} at {path} holds no episodes")
    return dataset, episodes


def loaded_agent(algo: str, path: Path, env_id: str) -> BaseAlgorithm:
    """
    A saved SB3 agent, checked to be a model of ``algo`` for ``env_id``'s spaces; ``UserError`` naming what does not fit.

    :param algo: rl_zoo3 algorithm name
    :param path: The model file
    :param env_id: The env it must act in
    """
    from rl_zoo3.utils import ALGOS

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no model file {path}")
    try:
        agent = ALGOS[algo].load(path, device="cpu")
    except Exception as error:  # a file of another algorithm, or not a model: whatever SB3 raises, it is one message
        raise UserError(
            f"{path} is not a {algo.upper()} model ({type(error).__name__}: {' '.join(str(error).split())[:200]}); "
            "pass the --algo it was trained with"
        ) from None
    env = gym.make(env_id)
    try:
        if agent.observation_space.shape != env.observation_space.shape or agent.action_space != env.action_space:
            raise UserError(
                f"{path} acts on observations of shape {agent.observation_space.shape} with actions {agent.action_space}, "
                f"but {env_id} has {env.observation_space.shape} and {env.action_space}: pass a model trained on {env_id}"
            )
    finally:
        env.close()
    return agent


def collect_entry(env_id: str, conf: Path | None = None) -> dict:
    """The ``collect`` settings (threshold, budgets) of an env's entry in ``hyperparams/dt.yml`` (or ``conf``)."""
    from sb3_equivariant.offline.config import dt_entry

    entry = dt_entry(env_id, conf).get("collect")
    if not entry:
        raise UserError(f"the dt.yml entry of {env_id} has no `collect:` settings (threshold, medium_timesteps, ...)")
    return entry


@dataclass(frozen=True)
class CollectSettings:
    """
    What ``collect_dataset`` records, checked when made: a request it cannot serve is a ``UserError`` before anything
    is trained (a dataset name already taken is found when it starts).

    :param env_id: Environment id
    :param algo: SB3 algorithm (rl_zoo3 name) of the agents
    :param quality: One of ``QUALITIES``
    :param episodes: Episodes to record
    :param name: Minari dataset id, ``(namespace/)name-vN``
    :param model: The agent to record (the expert for ``expert``, the medium agent for ``medium`` and
        ``medium-expert``) instead of training one
    :param expert_model: The expert (for ``ref_max_score`` and medium-expert) instead of training one
    :param seed: Seed of training and of the recorded resets
    :param policy: Policy of trained agents
    :param ref_episodes: Episodes for the reference scores
    :param save_agents: Folder to save trained agents in (``expert.zip``, ``medium.zip``), for reuse with ``model``;
        an agent is saved once it passed its checks, and a file already there is refused before anything is trained
    :param conf: ``dt.yml`` file with the ``collect`` settings (default: the package's)
    :param medium_timesteps: The medium agent's budget instead of the dt.yml entry's ``medium_timesteps``
    :param allow_below_threshold: Write the dataset even if the expert misses the threshold of the dt.yml entry
        (its reference score is then no expert's)
    """

    env_id: str
    algo: str
    quality: str
    episodes: int
    name: str
    _: KW_ONLY
    model: Path | None = None
    expert_model: Path | None = None
    seed: int = 0
    policy: str = "MlpPolicy"
    ref_episodes: int = 20
    save_agents: Path | None = None
    conf: Path | None = None
    medium_timesteps: int | None = None
    allow_below_threshold: bool = False

    def __post_init__(self) -> None:
        if self.quality not in QUALITIES:
            raise UserError(f"unknown quality {self.quality!r}; expected one of {', '.join(QUALITIES)}")
        require_positive(episodes=self.episodes, ref_episodes=self.ref_episodes)
        if self.medium_timesteps is not None:
            require_positive(medium_timesteps=self.medium_timesteps)
        if self.quality == "medium-expert" and self.episodes < 2:
            raise UserError(f"episodes {self.episodes}: a medium-expert dataset needs at least 2 (half medium, half expert)")
        check_dataset_id(self.name)
        self._check_agents_folder()

    def loaded_from(self, role: str) -> Path | None:
        """The model file the agent of ``role`` (``expert`` or ``medium``) is loaded from, ``None`` if it is trained."""
        if role == "expert":
            return self.expert_model or (self.model if self.quality == "expert" else None)
        return self.model

    def trains(self, role: str) -> bool:
        """Whether the agent of ``role`` is trained (the medium agent only for a dataset with medium episodes)."""
        return self.loaded_from(role) is None and (role == "expert" or self.quality in ("medium", "medium-expert"))

    def _check_agents_folder(self) -> None:
        if self.save_agents is None:
            return
        folder = Path(self.save_agents)
        if folder.exists() and not folder.is_dir():
            raise UserError(f"the agents' folder {folder} (--save-agents) is a file: choose a folder")
        taken = [str(folder / f"{role}.zip") for role in ("expert", "medium") if self.trains(role)]
        taken = [path for path in taken if Path(path).exists()]
        if taken:
            raise UserError(
                f"{' and '.join(taken)} already exist{'s' if len(taken) == 1 else ''}: nothing was trained; choose "
                "another --save-agents folder, or move the file away"
            )

    def save_agent(self, agent: BaseAlgorithm, role: str) -> None:
        """Save a trained agent of ``role`` into ``save_agents`` (if given), whole or not at all."""
        if self.save_agents is not None and self.trains(role):
            with atomic_path(Path(self.save_agents) / f"{role}.zip") as partial:
                agent.save(partial)


def _parts(
    quality: str, episodes: int, seed: int, expert: BaseAlgorithm, medium: BaseAlgorithm | None
) -> tuple[list[tuple[str, Policy, int]], list[str]]:
    """Who records how many episodes of a dataset of a quality, and who they are (for its metadata)."""
    parts: list[tuple[str, Policy, int]] = []
    agents: list[str] = []
    if medium is not None:
        parts.append(("medium", agent_policy(medium), episodes if quality == "medium" else episodes // 2))
        agents.append(f"medium: {type(medium.policy).__name__}")
    if quality in ("expert", "medium-expert"):
        parts.append(("expert", agent_policy(expert), episodes - sum(n for *_, n in parts)))
        agents.append(f"expert: {type(expert.policy).__name__}")
    if quality == "random":
        parts.append(("random", random_policy(expert.action_space, seed + 70_000), episodes))
    return parts, agents


def collect(env_id: str, algo: str, quality: str, episodes: int, name: str, **options: Any) -> Path:
    """
    ``collect_dataset`` with the ``CollectSettings`` of these arguments: the keyword form, as in
    ``collect("CartPole-v1", "ppo", "expert", 100, "cartpole/expert-v0", seed=1)``.

    :param env_id: Environment id
    :param algo: SB3 algorithm (rl_zoo3 name) of the agents
    :param quality: One of ``QUALITIES``
    :param episodes: Episodes to record
    :param name: Minari dataset id
    :param options: The other fields of ``CollectSettings`` (``model``, ``seed``, ``ref_episodes``, ...)
    :return: Where the dataset is
    """
    return collect_dataset(CollectSettings(env_id, algo, quality, episodes, name, **options))


def collect_dataset(settings: CollectSettings) -> Path:
    """
    Train (or load) SB3 agents, record ``settings.episodes`` episodes of the settings' quality and write them as
    Minari dataset ``settings.name``, with ``ref_min_score`` from a random policy and ``ref_max_score`` from the expert
    (``ref_episodes`` episodes each). ``medium-expert`` holds half medium and half expert episodes.

    :param settings: What to record
    :return: Where the dataset is
    """
    s = settings
    check_new_dataset(s.name)
    entry = collect_entry(s.env_id, s.conf)
    if s.medium_timesteps is not None:
        entry["medium_timesteps"] = s.medium_timesteps
    threshold = float(entry["threshold"])

    def trained(role: str, path: Path | None, scratch: Path) -> BaseAlgorithm:
        if path is not None:
            return loaded_agent(s.algo, path, s.env_id)
        print(f"training the {role} {s.algo.upper()} agent on {s.env_id} ...", flush=True)
        agent = train_agent(
            s.algo,
            s.env_id,
            timesteps=int(entry[f"{role}_timesteps"]),
            seed=s.seed,
            log_dir=scratch / role,
            threshold=threshold if role == "expert" else None,
            policy=s.policy,
        )
        return agent

    with tempfile.TemporaryDirectory(prefix="sb3-equivariant-collect-") as scratch:
        expert = trained("expert", s.loaded_from("expert"), Path(scratch))
        expert_ref = record(s.env_id, agent_policy(expert, deterministic=True), s.ref_episodes, s.seed + 50_000)
        ref_max = mean_return(expert_ref)
        if ref_max < threshold and not s.allow_below_threshold:
            raise RuntimeError(
                f"the expert's mean return is {ref_max:.1f} over {s.ref_episodes} episodes, below the threshold "
                f"{threshold:g}: raise `expert_timesteps` in dt.yml's collect settings, pass a better --expert-model, "
                "or pass --allow-below-threshold to write the dataset anyway"
            )
        s.save_agent(expert, "expert")
        random_ref = record(s.env_id, random_policy(expert.action_space, s.seed + 60_000), s.ref_episodes, s.seed + 60_000)
        ref_min = mean_return(random_ref)
        with_medium = s.quality in ("medium", "medium-expert")
        medium = trained("medium", s.loaded_from("medium"), Path(scratch)) if with_medium else None
        if medium is not None:
            s.save_agent(medium, "medium")
        parts, agents = _parts(s.quality, s.episodes, s.seed, expert, medium)
        buffers: list[EpisodeBuffer] = []
        summary = []
        for i, (role, act, n) in enumerate(parts):
            part = record(s.env_id, act, n, s.seed + 10_000 * (i + 1), start_id=len(buffers))
            buffers += part
            summary.append(f"{n} {role} episodes (mean return {mean_return(part):.1f})")
        path = write_dataset(
            s.name,
            buffers,
            s.env_id,
            algorithm_name=f"{s.algo.upper()} ({', '.join(agents)})" if agents else "random",
            author="sb3-equivariant collect",
            description=f"{s.quality} {s.env_id} dataset: " + ", ".join(summary),
            ref_min_score=ref_min,
            ref_max_score=ref_max,
            num_episodes_average_score=s.ref_episodes,
        )
    print(f"wrote {s.name} ({', '.join(summary)}; ref scores {ref_min:.1f} / {ref_max:.1f}) to {path}")
    return path

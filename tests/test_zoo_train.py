"""
rl_zoo3's train with the package's YAML keys (``python -m sb3_equivariant.experiments.zoo_train``): symmetric
normalisation saved with the model and loaded by stock ``rl_zoo3.enjoy`` and by ``-i``, ``rollout_buffer_class`` from
the YAML. Real processes and real training.
"""

from __future__ import annotations

import argparse
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th
import yaml
from processes import zoo_train
from rl_zoo3.utils import get_saved_hyperparams
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from sb3_equivariant.buffers import SymmetricRolloutBuffer
from sb3_equivariant.errors import UserError
from sb3_equivariant.experiments.zoo_train import EquivariantExperimentManager
from sb3_equivariant.groups import get_group
from sb3_equivariant.vec_normalize import SymmetricVecNormalize

pytestmark = pytest.mark.slow


ENV = "InvertedPendulum-v5"
EPSILON = 1e-4  # the initial count of running statistics
PENDULUM = {
    "n_envs": 2,
    "n_timesteps": 2048,
    "policy": "EquivMlpPolicy",
    "n_steps": 256,
    "batch_size": 128,
    "n_epochs": 2,
    "policy_kwargs": "dict(net_arch=[32, 32])",
    "normalize": "dict(norm_obs=True, norm_reward=False, symmetric=True)",
}


def write_conf(path: Path, env_id: str, entry: dict) -> Path:
    path.write_text(yaml.safe_dump({env_id: entry}))
    return path


def statistics(folder: Path) -> SymmetricVecNormalize:
    """The normalisation rl_zoo3 saved with the model in an experiment folder, unpickled as it was saved."""
    with (folder / ENV / "vecnormalize.pkl").open("rb") as f:
        return pickle.load(f)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """An rl_zoo3 log folder with a PPO agent trained behind symmetric normalisation, evaluated during training."""
    work = tmp_path_factory.mktemp("zoo")
    conf = write_conf(work / "conf.yml", ENV, PENDULUM)
    done = zoo_train("--algo", "ppo", "--env", ENV, "-conf", str(conf), "--eval-freq", "512", "--eval-episodes", "2",
                     "-f", "logs", cwd=work)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return work


def test_symmetric_statistics_are_saved_with_the_model_and_stock_enjoy_loads_them(trained):
    folder = trained / "logs" / "ppo" / f"{ENV}_1"
    assert type(statistics(folder)) is SymmetricVecNormalize
    saved, _ = get_saved_hyperparams(str(folder / ENV), test_mode=True)  # what rl_zoo3.enjoy reads
    assert saved["normalize"] == PENDULUM["normalize"] and saved["normalize_kwargs"]["symmetric"]
    enjoy = [sys.executable, "-m", "rl_zoo3.enjoy", "--algo", "ppo", "--env", ENV, "-f", "logs", "--exp-id", "1", "-n", "50",
             "--no-render", "--gym-packages", "sb3_equivariant"]  # fmt: skip
    enjoyed = subprocess.run(enjoy, cwd=trained, capture_output=True, text=True, timeout=600)
    assert enjoyed.returncode == 0, enjoyed.stderr[-3000:]
    assert "Loading running average" in enjoyed.stdout


def test_the_normalised_policy_is_exactly_equivariant_in_raw_observations(trained):
    folder = trained / "logs" / "ppo" / f"{ENV}_1"
    model = PPO.load(folder / f"{ENV}.zip", device="cpu")
    norm = VecNormalize.load(str(folder / ENV / "vecnormalize.pkl"), make_vec_env(ENV))
    spec = get_group(ENV)
    # only training steps (and the first reset of each env), each with its group images, reached the statistics:
    # the evaluations did not add theirs
    assert norm.obs_rms.count == pytest.approx((model.num_timesteps + PENDULUM["n_envs"]) * spec.order + EPSILON)
    assert np.ptp(norm.obs_rms.var) > 1e-3  # learnt statistics, not the identity

    raw = np.random.default_rng(0).normal(scale=[0.5, 0.2, 1.0, 1.0], size=(256, 4)).astype(np.float32)

    def actions(obs: np.ndarray) -> np.ndarray:
        with th.no_grad():
            distribution = model.policy.get_distribution(th.as_tensor(norm.normalize_obs(obs)))
        return distribution.distribution.mean.numpy()  # unclipped: no saturation hides an error

    for g in range(spec.order):
        error = np.abs(actions(spec.transform_obs(g, raw)) - spec.transform_action(g, actions(raw))).max()
        assert error < 1e-5, (g, error)
    norm.obs_rms.mean = norm.obs_rms.mean + 0.3  # a mean off the invariant subspace, as plain VecNormalize learns
    assert np.abs(actions(spec.transform_obs(1, raw)) - spec.transform_action(1, actions(raw))).max() > 1e-3


def test_continuing_training_loads_the_symmetric_statistics(trained):
    first = statistics(trained / "logs" / "ppo" / f"{ENV}_1")
    conf = write_conf(trained / "continue.yml", ENV, PENDULUM)
    agent = trained / "logs" / "ppo" / f"{ENV}_1" / f"{ENV}.zip"
    done = zoo_train("--algo", "ppo", "--env", ENV, "-conf", str(conf), "-i", str(agent), "-n", "512", "--eval-freq", "-1",
                     "-f", "logs", cwd=trained)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    second = statistics(trained / "logs" / "ppo" / f"{ENV}_2")
    # the statistics went on from the saved ones: 512 more steps and one reset per env, with their images
    assert type(second) is SymmetricVecNormalize
    assert second.obs_rms.count == pytest.approx(first.obs_rms.count + (512 + PENDULUM["n_envs"]) * get_group(ENV).order)


def manager(tmp_path: Path, env_id: str, entry: dict, algo: str = "ppo", **kwargs) -> EquivariantExperimentManager:
    tmp_path.mkdir(exist_ok=True)
    conf = write_conf(tmp_path / "conf.yml", env_id, entry)
    args = argparse.Namespace(algo=algo, env=env_id, seed=0)
    return EquivariantExperimentManager(
        args, algo, env_id, str(tmp_path / "logs"), seed=0, config=str(conf), verbose=0, log_interval=-1, **kwargs
    )


def test_the_evaluation_env_is_symmetric_synced_from_training_and_never_updated(tmp_path):
    experiment = manager(
        tmp_path, ENV, {**PENDULUM, "normalize": "symmetric"}, n_timesteps=1024, eval_freq=384, n_eval_episodes=2
    )
    model, saved = experiment.setup_experiment()
    assert saved["normalize"] == "dict(symmetric=True)"  # the short form, saved as settings rl_zoo3.enjoy evaluates
    experiment.learn(model)
    evaluation = next(c for c in experiment.callbacks if isinstance(c, EvalCallback))
    eval_env, train_env = evaluation.eval_env, model.get_vec_normalize_env()
    assert type(eval_env) is SymmetricVecNormalize and type(train_env) is SymmetricVecNormalize
    assert not eval_env.training and not eval_env.norm_reward and train_env.norm_reward
    order, n_envs = get_group(ENV).order, PENDULUM["n_envs"]
    assert len(evaluation.evaluations_timesteps) == 2
    # the evaluation env holds the training statistics of the last evaluation, not one of its own steps more
    at_last_evaluation = (evaluation.evaluations_timesteps[-1] + n_envs) * order + EPSILON
    assert eval_env.obs_rms.count == pytest.approx(at_last_evaluation)
    assert train_env.obs_rms.count == pytest.approx((model.num_timesteps + n_envs) * order + EPSILON)
    assert train_env.obs_rms.count > at_last_evaluation


@pytest.mark.parametrize("eval_env_kwargs", [None, {"reset_noise_scale": 0.0}])
def test_the_evaluation_env_gets_the_yaml_env_kwargs_unless_eval_env_kwargs_are_given(tmp_path, eval_env_kwargs):
    entry = {**PENDULUM, "env_kwargs": {"reset_noise_scale": 0.05}}
    experiment = manager(
        tmp_path, ENV, entry, n_timesteps=256, eval_freq=128, n_eval_episodes=1, eval_env_kwargs=eval_env_kwargs
    )
    model, _ = experiment.setup_experiment()
    evaluation = next(c for c in experiment.callbacks if isinstance(c, EvalCallback))
    assert model.get_env().get_attr("_reset_noise_scale") == [0.05, 0.05]
    assert evaluation.eval_env.get_attr("_reset_noise_scale") == [0.05 if eval_env_kwargs is None else 0.0]


CARTPOLE = {"n_envs": 2, "n_timesteps": 1024, "policy": "MlpPolicy", "n_steps": 64, "batch_size": 64, "n_epochs": 2}


def test_a_yaml_rollout_buffer_class_trains(tmp_path):
    entry = {**CARTPOLE, "rollout_buffer_class": "sb3_equivariant.buffers.SymmetricRolloutBuffer"}
    conf = write_conf(tmp_path / "conf.yml", "CartPole-v1", entry)
    done = zoo_train("--algo", "ppo", "--env", "CartPole-v1", "-conf", str(conf), "--eval-freq", "-1", "-f", "logs",
                     cwd=tmp_path)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    folder = tmp_path / "logs" / "ppo" / "CartPole-v1_1"
    model = PPO.load(folder / "CartPole-v1.zip", device="cpu")
    assert type(model.rollout_buffer) is SymmetricRolloutBuffer and model.num_timesteps == 1024
    saved, _ = get_saved_hyperparams(str(folder / "CartPole-v1"))
    assert saved["rollout_buffer_class"] == entry["rollout_buffer_class"]


def test_rollout_buffer_expressions_and_kwargs_are_evaluated_and_bad_paths_named(tmp_path):
    expression = "__import__('sb3_equivariant.buffers', fromlist=['SymmetricRolloutBuffer']).SymmetricRolloutBuffer"
    entry = {**CARTPOLE, "rollout_buffer_class": expression, "rollout_buffer_kwargs": "dict(group='CartPole-v1')"}
    model, _ = manager(tmp_path / "a", "CartPole-v1", entry, eval_freq=-1).setup_experiment()
    assert type(model.rollout_buffer) is SymmetricRolloutBuffer and model.rollout_buffer.group == "CartPole-v1"
    entry = {**CARTPOLE, "rollout_buffer_class": "sb3_equivariant.buffers.NoSuchBuffer"}
    with pytest.raises(UserError, match=r"rollout_buffer_class: cannot import 'sb3_equivariant\.buffers\.NoSuchBuffer'"):
        manager(tmp_path / "b", "CartPole-v1", entry, eval_freq=-1).setup_experiment()
    entry = {**CARTPOLE, "normalize": "dict(group='CartPole-v1')"}
    with pytest.raises(UserError, match=r"group=\.\.\. is for symmetric normalisation"):
        manager(tmp_path / "c", "CartPole-v1", entry, eval_freq=-1).setup_experiment()


def test_recurrent_ppo_gets_the_yaml_rollout_buffer_class_installed(tmp_path):
    from sb3_equivariant.recurrent_buffer import SymmetricRecurrentRolloutBuffer

    entry = {**CARTPOLE, "policy": "MlpLstmPolicy", "policy_kwargs": "dict(lstm_hidden_size=8)",
             "rollout_buffer_class": "sb3_equivariant.recurrent_buffer.SymmetricRecurrentRolloutBuffer"}  # fmt: skip
    model, _ = manager(tmp_path, "CartPoleNoVel-v1", entry, algo="ppo_lstm", eval_freq=-1).setup_experiment()
    buffer = model.rollout_buffer
    assert type(buffer) is SymmetricRecurrentRolloutBuffer and buffer.group == "CartPoleNoVel-v1"
    assert buffer.buffer_size == 64 and buffer.n_envs == 2 and buffer.hidden_state_shape == (64, 1, 2, 8)
    model.learn(256)  # the images of every minibatch trained on

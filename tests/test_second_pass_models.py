"""
Models and what they read: a gait clock whose phase step is not a finite number, a non-finite terminal observation
named by its env, and env ids from files (Decision Transformer checkpoints, Minari datasets) that must not import a
module: a registered id, or the env named on the command line.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from processes import cli, one_line_exit_2
from stable_baselines3.common.vec_env import DummyVecEnv

import sb3_equivariant  # noqa: F401
from sb3_equivariant.errors import UserError
from sb3_equivariant.groups import GroupSpec
from sb3_equivariant.vec_normalize import NonFiniteObservation, SymmetricVecNormalize
from sb3_equivariant.wrappers import GaitClock


# ------------------------------------------------------------------------------------------------ the gait clock
@pytest.mark.parametrize(
    ("period", "dt"), [(1e-320, None), (0.8, 1e308), (1e308, 1e-320), (math.inf, None), (math.nan, None), (-0.4, None)]
)
def test_a_clock_whose_phase_step_is_not_a_finite_positive_number_is_refused(period, dt):
    with pytest.raises(ValueError, match=r"GaitClock's (period|dt|phase step)"):
        GaitClock(gym.make("Pendulum-v1"), period=period, dt=dt)


@pytest.mark.parametrize("period", [np.float32(0.4), np.float64(0.4), np.int64(1)])
def test_a_clock_takes_numpy_scalars(period):
    env = GaitClock(gym.make("Pendulum-v1"), period=period, dt=np.float32(0.05))
    assert isinstance(env.period, float) and math.isfinite(env.increment) and env.increment > 0
    obs, _ = env.reset(seed=0)
    assert np.isfinite(env.step(env.action_space.sample())[0]).all() and np.isfinite(obs).all()


@pytest.mark.parametrize("value", [True, np.bool_(True), "0.4", None])
def test_a_clock_refuses_what_is_not_a_number(value):
    with pytest.raises(ValueError, match="GaitClock's period must be a positive number of seconds"):
        GaitClock(gym.make("Pendulum-v1"), period=value, dt=0.05)


# ------------------------------------------------------------------------------------ a terminal observation's env
class _NanTerminal(gym.Wrapper):
    """Pendulum whose episode ends at its second step with a NaN observation."""

    def step(self, action):
        obs, reward, _, truncated, info = self.env.step(action)
        self.count = getattr(self, "count", 0) + 1
        if self.count == 2:
            return obs * np.nan, reward, True, truncated, info
        return obs, reward, False, truncated, info


@pytest.mark.parametrize("training", [True, False])
def test_a_non_finite_terminal_observation_names_its_env(training):
    venv = SymmetricVecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1"), lambda: _NanTerminal(gym.make("Pendulum-v1"))]))
    venv.reset()
    venv.training = training
    venv.step(np.zeros((2, 1)))
    message = r"vectorised step 2: non-finite terminal observation \(env 1, coordinate 0"
    with pytest.raises(NonFiniteObservation, match=message):
        venv.step(np.zeros((2, 1)))


# ------------------------------------------------------------------------------------------- env ids from files
EVIL = "from pathlib import Path\nPath('imported').write_text('ran')\n"


def _checkpoint(path: Path, env_id: object) -> None:
    """A small standard Decision Transformer for CartPole, saved with ``env_id`` as its env."""
    from sb3_equivariant.offline.model import DecisionTransformer
    from sb3_equivariant.offline.train import DTAgent
    from sb3_equivariant.offline.windows import ActionScaler, StateNormalizer

    group = GroupSpec.trivial_group(4, 2, "discrete")
    model = DecisionTransformer(group, hidden=8, n_layers=1)
    agent = DTAgent(
        model,
        "CartPole-v1",
        "dt",
        normalizer=StateNormalizer(np.zeros(4, np.float32), np.ones(4, np.float32)),
        scaler=ActionScaler(gym.make("CartPole-v1").action_space),
        context=5,
        return_scale=100.0,
        target_return=100.0,
        dataset="none/none-v0",
    )
    agent.save(path)
    checkpoint = th.load(path, weights_only=True)
    checkpoint["env_id"] = env_id
    th.save(checkpoint, path)


@pytest.mark.parametrize("env_id", ["evilmod:CartPole-v1", "this:CartPole-v1", "NoSuchEnv-v0", 3])
def test_dt_eval_imports_no_module_a_checkpoint_names(tmp_path, env_id):
    (tmp_path / "evilmod.py").write_text(EVIL)
    _checkpoint(tmp_path / "model.pt", env_id)
    done = cli("dt-eval", "--checkpoint", "model.pt", "--eval-episodes", "1", cwd=tmp_path)
    assert one_line_exit_2(done) and "model.pt" in done.stderr and "--env" in done.stderr, done.stderr
    assert not (tmp_path / "imported").exists() and "Zen of Python" not in done.stdout + done.stderr
    assert "Beautiful is better" not in done.stdout


@pytest.mark.slow
def test_dt_eval_takes_the_env_from_the_command_line(tmp_path):
    """The user's --env replaces the checkpoint's; a module part there is the user's choice and is imported."""
    (tmp_path / "evilmod.py").write_text(EVIL)
    _checkpoint(tmp_path / "model.pt", "evilmod:CartPole-v1")
    done = cli("dt-eval", "--checkpoint", "model.pt", "--eval-episodes", "1", "--env", "CartPole-v1", cwd=tmp_path)
    assert done.returncode == 0 and "dt on CartPole-v1" in done.stdout, done.stderr
    assert not (tmp_path / "imported").exists()
    done = cli("dt-eval", "--checkpoint", "model.pt", "--eval-episodes", "1", "--env", "evilmod:CartPole-v1", cwd=tmp_path)
    assert done.returncode == 0 and (tmp_path / "imported").read_text() == "ran", done.stderr
    done = cli("dt-eval", "--checkpoint", "model.pt", "--eval-episodes", "1", "--env", "Pendulum-v1", cwd=tmp_path)
    assert one_line_exit_2(done) and "Pendulum-v1" in done.stderr, done.stderr


def test_a_registered_checkpoint_env_still_loads(tmp_path):
    from sb3_equivariant.offline.train import DTAgent

    _checkpoint(tmp_path / "model.pt", "CartPole-v1")
    assert DTAgent.load(tmp_path / "model.pt").env_id == "CartPole-v1"
    with pytest.raises(UserError, match=r"model.pt names the env 'this:CartPole-v1'.*--env"):
        _checkpoint(tmp_path / "model.pt", "this:CartPole-v1")
        DTAgent.load(tmp_path / "model.pt")


def _dataset_with_env_spec(name: str, spec: dict) -> None:
    """A local Minari dataset of a few CartPole episodes whose metadata records ``spec`` as its env."""
    import h5py
    from minari.storage.datasets_root_dir import get_dataset_path

    from sb3_equivariant.offline.collect import record, write_dataset

    write_dataset(
        name,
        record("CartPole-v1", lambda obs: int(obs[2] > 0), 2, seed=0),
        "CartPole-v1",
        author="tests",
        ref_min_score=0.0,
        ref_max_score=500.0,
    )
    data = get_dataset_path(name) / "data"
    text = json.dumps(spec)
    metadata = data / "metadata.json"
    if metadata.exists():  # Arrow datasets keep it in JSON
        content = json.loads(metadata.read_text())
        content["env_spec"] = content["eval_env_spec"] = text
        metadata.write_text(json.dumps(content))
    else:
        with h5py.File(data / "main_data.hdf5", "a") as f:
            f.attrs["env_spec"] = f.attrs["eval_env_spec"] = text


def _cartpole_spec(**changes) -> dict:
    spec = json.loads(gym.spec("CartPole-v1").to_json())
    return {**spec, **changes}


MODULE_ID = _cartpole_spec(id="evilmod:CartPole-v1", entry_point="evilmod:Env")
WRAPPED = _cartpole_spec(additional_wrappers=[{"name": "Evil", "entry_point": "evilmod:Evil", "kwargs": {}}])
DT_TRAIN = ["--steps", "1", "--out", "out", "--hidden", "8", "--eval-episodes", "1"]


@pytest.mark.parametrize(("name", "spec"), [("test/moduleid-v0", MODULE_ID), ("test/wrapper-v0", WRAPPED)])
def test_dt_train_imports_no_module_a_dataset_names(tmp_path, name, spec):
    _dataset_with_env_spec(name, spec)
    (tmp_path / "evilmod.py").write_text(EVIL)
    done = cli("dt-train", "--dataset", name, *DT_TRAIN, cwd=tmp_path)
    assert one_line_exit_2(done) and name in done.stderr and "--env" in done.stderr, done.stderr
    assert not (tmp_path / "imported").exists() and not (tmp_path / "out").exists()


@pytest.mark.slow
def test_dt_train_makes_the_registered_env_or_the_users(tmp_path):
    """A dataset's registered id is made from gymnasium's registry, not the file's entry point; --env replaces it."""
    _dataset_with_env_spec("test/entrypoint-v0", _cartpole_spec(entry_point="evilmod:Env"))
    _dataset_with_env_spec("test/usersenv-v0", MODULE_ID)
    (tmp_path / "evilmod.py").write_text(EVIL)
    done = cli("dt-train", "--dataset", "test/entrypoint-v0", *DT_TRAIN, cwd=tmp_path)
    assert done.returncode == 0 and (tmp_path / "out" / "model.pt").is_file(), done.stderr
    done = cli("dt-train", "--dataset", "test/usersenv-v0", *DT_TRAIN[:3], "out2", *DT_TRAIN[4:], "--env", "CartPole-v1",
               cwd=tmp_path)  # fmt: skip
    assert done.returncode == 0 and (tmp_path / "out2" / "model.pt").is_file(), done.stderr
    assert not (tmp_path / "imported").exists()


def test_dt_compare_imports_no_module_a_dataset_names(tmp_path):
    name = "test/comparemodule-v0"
    _dataset_with_env_spec(name, MODULE_ID)
    (tmp_path / "evilmod.py").write_text(EVIL)
    done = cli("dt-compare", "--dataset", name, "--steps", "1", "--seeds", "1", "--out", "out", cwd=tmp_path)
    assert one_line_exit_2(done) and name in done.stderr and "--env" in done.stderr, done.stderr
    assert not (tmp_path / "imported").exists() and not (tmp_path / "out").exists()

"""
What a hostile or careless user can do to the package and what it must not do back: delete what is not its own,
count a copied run as another, run code from a checkpoint, hide results from other users, accept input it cannot
train on, stumble on damaged records, let NaNs into its statistics, and fail with a traceback or a wrong exit code.
"""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from processes import cli, one_line_exit_2
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.env_util import make_vec_env

import sb3_equivariant  # noqa: F401
from sb3_equivariant.experiments.report import aggregate
from sb3_equivariant.experiments.runs import Run, RunKind, finished_result, made_with
from sb3_equivariant.export import export_actor
from sb3_equivariant.files import atomic_write
from sb3_equivariant.vec_normalize import NonFiniteObservation, SymmetricVecNormalize

TINY = ["compare", "--policies", "MlpPolicy", "--seeds", "1", "--timesteps", "256", "--eval-freq", "128",
        "--eval-episodes", "1", "--jobs", "1", "-params", "n_steps:128", "batch_size:64", "n_epochs:1"]  # fmt: skip


#: The settings of the folder the hand-made records are checked against
SETTINGS = {"command": "compare", "version": "0", "timesteps": 200, "arms": {"a": {}, "b": {}}}


def record(arm: str, seed: int) -> dict:
    return {
        "made_with": made_with(SETTINGS, arm),
        "arm": arm,
        "seed": seed,
        "status": "finished",
        "eval_timesteps": [100, 200],
        "eval_returns": [1.0, 2.0],
        "episodes": {},
        "equivariance": {},
        "timesteps": 200,
        "wall_time": 1.0,
    }


SPEC = RunKind(
    command=lambda run: [], read=lambda run: {}, incomplete=lambda result: None, progress=lambda run: None, budget=200
)


# ------------------------------------------------------------------------------------ what is not ours stays
def test_overwrite_refuses_a_folder_that_is_not_a_comparison_and_deletes_nothing(tmp_path):
    """A project with TensorBoard's runs/ folder, or a settings.json of its own, is not a results folder."""
    (tmp_path / "runs" / "Dec17_tensorboard").mkdir(parents=True)
    (tmp_path / "runs" / "Dec17_tensorboard" / "events.out").write_text("logs")
    (tmp_path / "train.py").write_text("print('my code')")
    done = cli(*TINY, "--out", ".", "--overwrite", cwd=tmp_path)
    assert one_line_exit_2(done) and "is not empty and was not made by compare" in done.stderr, done.stderr
    assert (tmp_path / "train.py").read_text() == "print('my code')" and (tmp_path / "runs" / "Dec17_tensorboard").is_dir()
    other = tmp_path / "other"
    other.mkdir()
    (other / "settings.json").write_text(json.dumps({"learning_rate": 0.1}))
    (other / "notes.md").write_text("mine")
    done = cli(*TINY, "--out", "other", "--overwrite", cwd=tmp_path)
    assert one_line_exit_2(done) and "made by an earlier version" in done.stderr, done.stderr
    assert (other / "notes.md").read_text() == "mine"
    assert sorted(p.name for p in other.iterdir()) == ["notes.md", "settings.json"]


def test_a_run_copied_into_another_slot_is_not_counted(tmp_path, capsys):
    """The record of seed 0 in seed 1's folder (or another arm's) is not seed 1's result: it is made again."""
    for arm, seed, content in (("a", 1, record("a", 0)), ("b", 0, record("a", 0)), ("a", 0, record("a", 0))):
        run = Run(arm, seed, tmp_path)
        run.dir.mkdir(parents=True)
        run.record.write_text(json.dumps(content))
    assert finished_result(Run("a", 0, tmp_path), SPEC, made_with(SETTINGS, "a")) is not None
    assert finished_result(Run("a", 1, tmp_path), SPEC, made_with(SETTINGS, "a")) is None
    assert finished_result(Run("b", 0, tmp_path), SPEC, made_with(SETTINGS, "b")) is None
    out = capsys.readouterr().out
    assert "the record is of a seed 0, not of a seed 1): running it again" in out and "not of b seed 0" in out


@pytest.mark.parametrize(
    "damage",
    [
        {"eval_returns": "high"},
        {"eval_timesteps": [100]},
        {"eval_returns": [1.0, None]},
        {"episodes": []},
        {"equivariance": {"policy": "small"}},
        {"seed": "0"},
        {"wall_time": "1 min"},
    ],
)
def test_a_damaged_record_is_a_run_to_redo(tmp_path, damage):
    run = Run("a", 0, tmp_path)
    run.dir.mkdir(parents=True)
    expected = made_with(SETTINGS, "a")
    run.record.write_text(json.dumps({**record("a", 0), **damage}))
    assert finished_result(run, SPEC, expected) is None
    missing = {key: value for key, value in record("a", 0).items() if key != "eval_returns"}
    run.record.write_text(json.dumps(missing))
    assert finished_result(run, SPEC, expected) is None
    run.record.write_bytes(b"\xff\xfe not json")
    assert finished_result(run, SPEC, expected) is None


@pytest.mark.parametrize(
    ("content", "message"),
    [("[1, 2]", "is not the settings file of a comparison"), ('{"command": "compare", "arms"', "is damaged")],
)
def test_a_damaged_settings_file_is_one_line_naming_it(tmp_path, content, message):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "settings.json").write_text(content)
    manifest = {"written_by": "sb3-equivariant", "command": "compare", "files": ["manifest.json", "settings.json"], "open": []}
    (tmp_path / "out" / "manifest.json").write_text(json.dumps(manifest))
    done = cli(*TINY, "--out", "out", cwd=tmp_path)
    assert one_line_exit_2(done) and message in done.stderr and "out/settings.json" in done.stderr, done.stderr
    assert "--overwrite" in done.stderr


# ------------------------------------------------------------------------------------------ nothing is run
class _Payload:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


@pytest.mark.slow
def test_a_crafted_checkpoint_runs_no_code(tmp_path):
    marker = tmp_path / "owned"
    with open(tmp_path / "model.pt", "wb") as f:
        pickle.dump({"env_id": "CartPole-v1", "kind": _Payload(marker)}, f)
    th.save({"env_id": "CartPole-v1", "kind": _Payload(marker)}, tmp_path / "model2.pt")
    (tmp_path / "garbage.pt").write_bytes(b"12345 not a checkpoint")
    for name in ("model.pt", "model2.pt", "garbage.pt"):
        done = cli("dt-eval", "--checkpoint", name, "--eval-episodes", "1", cwd=tmp_path)
        assert one_line_exit_2(done) and "is not a Decision Transformer checkpoint" in done.stderr, done.stderr
    assert not marker.exists()


# --------------------------------------------------------------------------------------- results are shared
@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_written_files_get_the_mode_of_any_new_file(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        atomic_write(tmp_path / "summary.md", "text")
        model = PPO("EquivMlpPolicy", "CartPole-v1", n_steps=64, batch_size=64)
        export_actor(model, tmp_path / "policy.pt", "torchscript", check=False)
    finally:
        os.umask(old)
    assert (tmp_path / "summary.md").stat().st_mode & 0o777 == mode
    assert (tmp_path / "policy.pt").stat().st_mode & 0o777 == mode


# ------------------------------------------------------------------------------------- input checked first
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--policies", "EquivMlpPolicy:NoSuch"], "no symmetry group is registered for 'NoSuch'"),
        (["--policies", "EquivMlpPolicy:Pendulum-v1"], "group 'Pendulum-v1' acts on 3-dimensional observations"),
        (["--policies", "MlpPolicy", "--seed", str(2**32)], "a seed must be below 2**32"),
        (["--policies", "EquivMlpPolicy@²"], "joined by x"),
        (
            ["--env", "MountainCar-v0", "--conf", "MOUNTAIN", "--policies", "MlpPolicy,mirror-loss"],
            "arm mirror-loss needs a symmetry group, and none is registered as 'MountainCar-v0'",
        ),
    ],
)
def test_an_arm_that_cannot_train_is_refused_before_anything_is_created(tmp_path, args, message):
    conf = tmp_path / "mountain.yml"
    conf.write_text("MountainCar-v0:\n  policy: 'MlpPolicy'\n  n_timesteps: 256\n")
    work = tmp_path / "work"
    work.mkdir()
    args = [str(conf) if a == "MOUNTAIN" else a for a in args]
    done = cli("compare", "--timesteps", "256", *args, "--out", "out", cwd=work)
    assert one_line_exit_2(done) and message in done.stderr, done.stderr
    assert list(work.iterdir()) == []


@pytest.mark.slow
def test_a_plain_comparison_works_on_an_env_without_a_group(tmp_path):
    conf = tmp_path / "mountain.yml"
    conf.write_text("MountainCar-v0:\n  policy: 'MlpPolicy'\n  n_timesteps: 256\n")
    done = cli(*TINY, "--env", "MountainCar-v0", "--conf", str(conf), "--out", "out", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "| MlpPolicy | 1 |" in (tmp_path / "out" / "summary.md").read_text()


# ------------------------------------------------------------------------------------------- clear messages
@pytest.mark.slow
def test_collect_with_a_model_of_another_algorithm_or_env_says_so(tmp_path):
    PPO("MlpPolicy", "CartPole-v1", n_steps=64, batch_size=64).save(tmp_path / "ppo_cartpole.zip")
    SAC("MlpPolicy", "Pendulum-v1").save(tmp_path / "sac_pendulum.zip")
    env = {**os.environ, "MINARI_DATASETS_PATH": str(tmp_path / "minari")}
    for algo, model, message in (
        ("sac", "ppo_cartpole.zip", "is not a SAC model"),
        ("ppo", "sac_pendulum.zip", "is not a PPO model"),
        ("ppo", "ppo_cartpole.zip", "pass a model trained on InvertedPendulum-v5"),
    ):
        env_id = "InvertedPendulum-v5" if "trained on" in message else "CartPole-v1"
        done = cli("collect", "--env", env_id, "--algo", algo,
                   "--quality", "expert", "--episodes", "2", "--model", model, "--name", "test/x-v0", cwd=tmp_path,
                   env=env)  # fmt: skip
        assert one_line_exit_2(done) and message in done.stderr, done.stderr
    assert not (tmp_path / "minari").exists() or not any((tmp_path / "minari").rglob("*.hdf5"))


def test_an_internal_error_is_exit_1_not_a_user_error(tmp_path):
    """A fault of ours (here a ValueError raised deep inside) is not reported as bad input."""
    code = (
        "import sb3_equivariant.experiments.compare as c\n"
        "def broken(*args, **kwargs):\n    raise ValueError('an internal fault')\n"
        "c.compare_runs = broken\n"
        "from sb3_equivariant.cli import main\n"
        "main(['compare', '--out', 'out'])\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 1 and "ValueError: an internal fault" in done.stderr and "--debug" in done.stderr


@pytest.mark.slow
def test_train_help_gives_the_defaults_and_the_algorithms_with_a_yaml_file(tmp_path):
    done = cli("train", "--help", cwd=tmp_path)
    assert done.returncode == 0
    assert "it has one for a2c, ars, crossq, dqn, ppo, ppo_lstm, ppo_mask, qrdqn, sac, td3, tqc, trpo" in done.stdout
    assert "trusted input only" in done.stdout
    assert "(default: ppo)" in done.stdout  # rl_zoo3's options with their defaults


def test_a_missing_extra_is_said_before_any_argument_is_asked_for(tmp_path):
    hide = "import sys\nsys.modules['minari'] = None  # as if not installed\nfrom sb3_equivariant.cli import main\n"
    done = subprocess.run([sys.executable, "-c", hide + "main(['collect'])"], cwd=tmp_path, capture_output=True, text=True)
    assert one_line_exit_2(done) and 'pip install "sb3-equivariant[offline]"' in done.stderr, done.stderr


def test_exported_torchscript_outputs_carry_no_autograd_history(tmp_path):
    model = PPO("EquivMlpPolicy", "Pendulum-v1", n_steps=64, batch_size=64)
    export_actor(model, tmp_path / "policy.pt", "torchscript")
    action = th.jit.load(str(tmp_path / "policy.pt"))(th.zeros(2, 3))
    assert action.grad_fn is None and not action.requires_grad


# ----------------------------------------------------------------------------------------- no NaN gets in
class _NanAt(gym.Wrapper):
    """Pendulum whose reward (or observation) is NaN at one step."""

    def __init__(self, env: gym.Env, step: int, what: str) -> None:
        super().__init__(env)
        self.at, self.what, self.count = step, what, 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.count += 1
        if self.count == self.at:
            obs, reward = (obs * np.nan, reward) if self.what == "observation" else (obs, float("nan"))
        return obs, reward, terminated, truncated, info


@pytest.mark.parametrize(("what", "training"), [("reward", True), ("observation", False)])
def test_symmetric_normalisation_refuses_a_nan_naming_the_step(what, training):
    venv = SymmetricVecNormalize(make_vec_env(lambda: _NanAt(gym.make("Pendulum-v1"), 3, what), n_envs=1, seed=0))
    venv.reset()
    venv.training = training
    for _ in range(2):
        venv.step(np.zeros((1, 1)))
    statistics = venv.ret_rms if what == "reward" else venv.obs_rms
    before = (statistics.mean.copy(), statistics.var.copy())
    with pytest.raises(NonFiniteObservation, match=rf"vectorised step 3: non-finite {what} \(env 0"):
        venv.step(np.zeros((1, 1)))
    assert np.array_equal(before[0], statistics.mean) and np.array_equal(before[1], statistics.var)  # left as they were


def test_a_tiny_budget_still_reports_the_equivariance_it_measured(tmp_path):
    """PPO's one rollout of 2048 steps ends after the last evaluation at 2000: its measurement is shown, not '-'."""
    result = {
        **record("EquivMlpPolicy", 0),
        "eval_timesteps": [1000, 2000],
        "eval_returns": [10.0, 20.0],
        "equivariance": {"timestep": [2048.0], "policy": [2e-10], "value": [1e-10]},
    }
    summary = aggregate([result], ["EquivMlpPolicy"], tmp_path, title="tiny", threshold=None, budget=2048, failures=[])
    assert "| EquivMlpPolicy | 1 | 20.0 | 2.0e-10 |" in summary

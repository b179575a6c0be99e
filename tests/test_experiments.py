"""
Experiments through rl_zoo3: the callbacks' TensorBoard keys, the bootstrap statistics, ``compare`` and
``generalize`` end to end with tiny budgets, the summary's intervals and ratios, rl_zoo3's train / enjoy / optimize,
and every YAML entry.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.policies import ActorCriticPolicy
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import sb3_equivariant  # noqa: F401
from sb3_equivariant.buffers import SymmetricRolloutBuffer
from sb3_equivariant.callbacks import CumulativeReturnCallback, EquivarianceCallback
from sb3_equivariant.experiments import stats
from sb3_equivariant.experiments.arms import arm_changes
from sb3_equivariant.experiments.compare import compare
from sb3_equivariant.experiments.entries import yaml_threshold
from sb3_equivariant.experiments.generalize import generalize
from sb3_equivariant.experiments.report import aggregate
from sb3_equivariant.experiments.zoo_train import class_value
from sb3_equivariant.extras import env_packages, import_env_package
from sb3_equivariant.groups import get_group
from sb3_equivariant.policies.mirror_loss import MirrorLossActorCriticPolicy

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent


def scalars(log_dir: Path) -> dict[str, list[float]]:
    events = EventAccumulator(str(next(log_dir.rglob("events.out.tfevents.*"))))
    events.Reload()
    return {tag: [e.value for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]}


@pytest.mark.parametrize(("algo", "env_id", "second"), [(PPO, "CartPole-v1", "value"), (SAC, "InvertedPendulum-v5", "q")])
def test_callbacks_write_their_keys_to_tensorboard(tmp_path, algo, env_id, second):
    for policy in ("EquivMlpPolicy", "MlpPolicy"):
        kwargs = dict(n_steps=128) if algo is PPO else dict(learning_starts=100, policy_kwargs=dict(net_arch=[16]))
        model = algo(policy, env_id, tensorboard_log=str(tmp_path / policy), seed=0, **kwargs)
        equivariance = EquivarianceCallback(eval_freq=128, n_states=64, log_path=str(tmp_path / f"{policy}.csv"))
        cumulative = CumulativeReturnCallback(threshold=1)  # every episode returns at least 1: reached after 10
        model.learn(768, callback=[equivariance, cumulative], log_interval=1)
        cumulative.on_training_end()  # rl_zoo3 calls it a second time: harmless
        logged = scalars(tmp_path / policy)
        assert {"equivariance/policy", f"equivariance/{second}", "rollout/cumulative_return"} <= set(logged)
        errors = logged["equivariance/policy"] + logged[f"equivariance/{second}"]
        assert (max(errors) < 1e-5) if policy == "EquivMlpPolicy" else (max(errors) > 1e-4)
        assert cumulative.threshold_timestep is not None and "rollout/threshold_timestep" in logged
        assert np.isclose(logged["rollout/cumulative_return"][-1], np.mean(cumulative.returns), rtol=1e-5)
        assert len(equivariance.history) >= 3 and (tmp_path / f"{policy}.csv").read_text().startswith("timestep,policy")


def test_bootstrap_statistics():
    point, low, high = stats.iqm_ci(np.array([1.0, 2, 3, 4, 100]))
    assert point == pytest.approx(3.0) and low <= point <= high < 100
    ratio, low, high = stats.ratio_ci(np.array([10.0, 12, 11, 9]), np.array([20.0, 24, 22, 18]))
    assert ratio == pytest.approx(0.5) and low < 0.5 < high < 1


def test_compare_end_to_end_and_resume(tmp_path, capsys):
    out = tmp_path / "cmp"
    summary = compare("ppo", "CartPole-v1", 2, 2000, 2, ["EquivMlpPolicy", "MlpPolicy"], out, eval_freq=500, eval_episodes=2)
    for name in ("summary.md", "eval_returns.csv", "cumulative_returns.csv", "equivariance.csv", "threshold.csv"):
        assert (out / name).stat().st_size > 0, name
    for name in ("learning_curves", "equivariance"):
        assert (out / f"{name}.png").read_bytes()[:4] == b"\x89PNG" and (out / f"{name}.pdf").read_bytes()[:4] == b"%PDF"
    assert "EquivMlpPolicy / MlpPolicy" in summary
    result = json.loads((out / "runs" / "EquivMlpPolicy" / "seed0" / "result.json").read_text())
    assert result["eval_timesteps"][-1] > 1500 and max(result["equivariance"]["policy"]) < 1e-5
    # the summary gives each arm's median wall time per run, from the records
    row = next(line for line in summary.splitlines() if line.startswith("| EquivMlpPolicy |"))
    records = [out / "runs" / "EquivMlpPolicy" / f"seed{s}" / "result.json" for s in (0, 1)]
    times = [json.loads(path.read_text())["wall_time"] for path in records]
    assert "wall time per run (median)" in summary and row.endswith(f"| {np.median(times) / 60:.1f} min |")
    # a second call finds every run finished and only aggregates
    capsys.readouterr()
    compare("ppo", "CartPole-v1", 2, 2000, 2, ["EquivMlpPolicy", "MlpPolicy"], out, eval_freq=500, eval_episodes=2)
    assert "4 runs: 4 already finished, 0 to go" in capsys.readouterr().out
    assert json.loads((out / "settings.json").read_text())["eval_freq"] == 500


def test_arm_widths_change_only_that_arms_hidden_units(tmp_path):
    """EquivMlpPolicy@16x16 trains 16 x 16 networks next to a plain arm with the entry's units; the widths are checked."""
    compare("ppo", "CartPole-v1", 1, 1000, 2, ["EquivMlpPolicy@16x16", "MlpPolicy"], tmp_path, eval_freq=500, eval_episodes=1)
    arms = json.loads((tmp_path / "settings.json").read_text())["arms"]
    assert "policy_kwargs" not in arms["MlpPolicy"]["changes"] and arms["EquivMlpPolicy@16x16"]["group"] is not None
    for arm, units in (("EquivMlpPolicy@16x16", 16), ("MlpPolicy", 64)):
        model = PPO.load(next((tmp_path / "runs" / arm / "seed0").rglob("CartPole-v1.zip")), device="cpu")
        assert model.policy.mlp_extractor.latent_dim_pi == units and model.policy.mlp_extractor.latent_dim_vf == units
        assert (arm == "MlpPolicy") == (type(model.policy) is ActorCriticPolicy)
    assert "EquivMlpPolicy@16x16 / MlpPolicy" in (tmp_path / "summary.md").read_text()
    entry = {"policy_kwargs": "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"}
    kwargs = arm_changes("EquivMlpPolicy:Reacher-v5/C8@96x96", entry, "sac")["policy_kwargs"]
    assert eval(kwargs, {"nn": th.nn}) == dict(net_arch=[96, 96], activation_fn=th.nn.Tanh, group="Reacher-v5/C8")
    for arm, message in (
        ("MlpPolicy@", "@WIDTHS are the hidden layers' units joined by x"),
        ("MlpPolicy@64x0", "joined by x"),
        ("MlpPolicy@64,64", "joined by x"),
        ("Mlp@64", "unknown arm 'Mlp@64'"),
        ("augmented:CartPole-v1@8", "only EquivMlpPolicy and relaxed arms take a group"),
    ):
        with pytest.raises(ValueError, match=message):
            arm_changes(arm, entry, "ppo")
    cli = subprocess.run(
        [
            sys.executable,
            "-m",
            "sb3_equivariant.cli",
            "compare",
            "--policies",
            "MlpPolicy@64x0",
            "--out",
            str(tmp_path / "cli"),
        ],
        capture_output=True,
        text=True,
    )
    assert cli.returncode == 2 and "joined by x" in cli.stderr and "Traceback" not in cli.stderr
    assert not (tmp_path / "cli").exists()


def test_compare_on_policy_augmented_and_mirror_loss_arms(tmp_path):
    """PPO's augmented arm trains through SymmetricRolloutBuffer, its mirror-loss arm with MirrorLossMlpPolicy."""
    compare("ppo", "CartPole-v1", 1, 1000, 2, ["augmented", "mirror-loss"], tmp_path, eval_freq=500, eval_episodes=1)
    arms = json.loads((tmp_path / "settings.json").read_text())["arms"]
    assert arms["augmented"]["changes"] == {
        "policy": "'MlpPolicy'",
        "rollout_buffer_class": "'sb3_equivariant.buffers.SymmetricRolloutBuffer'",
    }
    assert arms["mirror-loss"]["changes"] == {"policy": "'MirrorLossMlpPolicy'"}
    augmented = PPO.load(next((tmp_path / "runs" / "augmented" / "seed0").rglob("CartPole-v1.zip")), device="cpu")
    assert type(augmented.rollout_buffer) is SymmetricRolloutBuffer and type(augmented.policy) is ActorCriticPolicy
    mirror = PPO.load(next((tmp_path / "runs" / "mirror-loss" / "seed0").rglob("CartPole-v1.zip")), device="cpu")
    assert type(mirror.policy) is MirrorLossActorCriticPolicy


def test_generalize_tiny(tmp_path):
    summary = generalize("ppo", "CartPole-v1", 1, 1000, 2, tmp_path, coordinate=2, eval_episodes=2)
    rows = (tmp_path / "generalize.csv").read_text().splitlines()
    assert len(rows) == 3
    equivariant = next(r for r in rows if r.startswith("EquivMlpPolicy")).split(",")
    assert float(equivariant[-1]) == 0.0  # exactly mirrored states, exactly equivariant policy: identical returns
    assert "mirrored side" in summary


def zoo(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "rl_zoo3.train", "--gym-packages", "sb3_equivariant", "--num-threads", "1", *args]
    return subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=600)


def test_rl_zoo3_train_enjoy_and_optimize_with_sqlite(tmp_path):
    conf = str(ROOT / "hyperparams" / "ppo.yml")
    done = zoo("--algo", "ppo", "--env", "CartPole-v1", "-conf", conf, "-n", "1000", "-f", "logs", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    model = next((tmp_path / "logs" / "ppo").glob("CartPole-v1_*/CartPole-v1.zip"))
    loaded = PPO.load(model)
    assert type(loaded.policy).__name__ == "EquivActorCriticPolicy"
    enjoy = [sys.executable, "-m", "rl_zoo3.enjoy", "--algo", "ppo", "--env", "CartPole-v1", "-f", "logs", "-n", "50"]
    enjoyed = subprocess.run([*enjoy, "--no-render", "--gym-packages", "sb3_equivariant"], cwd=tmp_path, capture_output=True)
    assert enjoyed.returncode == 0, enjoyed.stderr[-2000:]
    storage = f"sqlite:///{tmp_path / 'optuna.db'}"
    tuned = zoo(
        "--algo", "ppo", "--env", "CartPole-v1", "-conf", conf, "-n", "1000", "-optimize", "--n-trials", "2",
        "--n-jobs", "1", "--storage", storage, "--study-name", "equiv", "--sampler", "random", "--pruner", "none",
        "--eval-episodes", "2", "-f", "logs-opt", cwd=tmp_path,
    )  # fmt: skip
    assert tuned.returncode == 0, tuned.stderr[-3000:]
    import optuna

    study = optuna.load_study(study_name="equiv", storage=storage)
    assert len([t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]) == 2


def test_cli_train_wrapper(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "sb3_equivariant.cli", "train", "--algo", "sac", "--env", "InvertedPendulum-v5", "-n", "300",
         "-f", "logs", "--hyperparams", "learning_starts:100"],
        cwd=tmp_path, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert next((tmp_path / "logs" / "sac").glob("InvertedPendulum-v5_*/InvertedPendulum-v5.zip"))


def yaml_entries() -> list[tuple[str, str]]:
    import yaml

    return [
        (algo, env_id)
        for algo in ("ppo", "a2c", "td3", "sac", "tqc", "crossq", "dqn", "qrdqn")
        for env_id in yaml.safe_load((ROOT / "hyperparams" / f"{algo}.yml").read_text())
    ]


@pytest.mark.parametrize(("algo", "env_id"), yaml_entries(), ids=[f"{a}-{e}" for a, e in yaml_entries()])
def test_every_yaml_entry_builds_an_equivariant_model(algo, env_id):
    """Each entry's settings are accepted by its algorithm, and its env has a group the policy can use."""
    import yaml
    from rl_zoo3 import ALGOS
    from rl_zoo3.exp_manager import ExperimentManager
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.noise import NormalActionNoise

    params = dict(yaml.safe_load((ROOT / "hyperparams" / f"{algo}.yml").read_text())[env_id])
    assert params["policy"] in ("EquivMlpPolicy", "EquivMultiInputPolicy", "EquivCnnPolicy") and params["n_timesteps"] > 0
    assert yaml_threshold(params) is not None
    params.pop("callback")
    params.pop("normalize", None)  # rl_zoo3 wraps the env with it (tests/test_zoo_train.py); not an algorithm setting
    for package in env_packages(env_id)[1:]:  # as rl_zoo3's --gym-packages (gymnasium-robotics' mazes)
        import_env_package(package)
    wrapper = class_value("env_wrapper", params.pop("env_wrapper")) if "env_wrapper" in params else None
    env = make_vec_env(env_id, n_envs=min(params.pop("n_envs", 1), 2), wrapper_class=wrapper)
    params.pop("n_timesteps")
    if "noise_type" in params:
        assert params.pop("noise_type") == "normal"
        dim = env.action_space.shape[0]
        params["action_noise"] = NormalActionNoise(np.zeros(dim), params.pop("noise_std") * np.ones(dim))
    for key in ("policy_kwargs", "replay_buffer_kwargs"):
        if isinstance(params.get(key), str):
            params[key] = eval(params[key])
    if "replay_buffer_class" in params:
        params["replay_buffer_class"] = class_value("replay_buffer_class", params["replay_buffer_class"])
    params = ExperimentManager._preprocess_schedules(params)
    model = ALGOS[algo](env=env, seed=0, **params)
    assert model.policy.group_spec is get_group(env_id)


def test_summary_gives_no_interval_below_three_seeds_and_no_ratio_when_nobody_reached(tmp_path):
    results = [fake_result("a", 0, [1.0, 2.0]), fake_result("b", 0, [1.0, 3.0])]
    summary = aggregate(results, ["a", "b"], tmp_path, title="t", threshold=50.0, budget=200, failures=[])
    assert "no intervals: an arm has 1 seed," in summary and "2 finished runs" in summary
    assert "| a | 1 | 2.0 |" in summary and "[" not in summary.split("## ")[0].split("|---")[1]
    assert "a / b: **not reached** (no run of either arm reached 50)" in summary
    three = [fake_result(arm, seed, [1.0, 10.0 * seed + (arm == "b")]) for arm in "ab" for seed in range(3)]
    summary = aggregate(three, ["a", "b"], tmp_path, title="t", threshold=15.0, budget=200, failures=[])
    assert "IQM over seeds with 95% bootstrap intervals." in summary and "| a | 3 | 10.0 [" in summary
    assert "a / b: **1.00 [" in summary  # both arms reach 15 with seed 2 at step 200
    for name in ("learning_curves", "equivariance"):
        assert (tmp_path / f"{name}.pdf").read_bytes()[:4] == b"%PDF"
        assert (tmp_path / f"{name}.png").read_bytes()[:4] == b"\x89PNG"


def fake_result(arm: str, seed: int, returns: list[float]) -> dict:
    return {
        "arm": arm,
        "seed": seed,
        "eval_timesteps": [100 * (i + 1) for i in range(len(returns))],
        "eval_returns": returns,
        "episodes": {},
        "equivariance": {},
        "wall_time": 1.0,
    }

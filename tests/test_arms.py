"""
The arms of a comparison: their names parsed (policy, weight, group, clock, widths), what each changes in an rl_zoo3
YAML entry per algorithm, and the arms refused before anything is created.
"""

import subprocess
import sys

import pytest

from sb3_equivariant.errors import UserError
from sb3_equivariant.experiments.arms import ARMS, arm_changes, parse_arm
from sb3_equivariant.experiments.compare import compare
from sb3_equivariant.experiments.runs import Run
from sb3_equivariant.experiments.zoo import ZooRuns, ZooSettings
from sb3_equivariant.wrappers import DEFAULT_PERIOD

ENV = "InvertedPendulum-v5"


def test_compare_rejects_bad_arms(tmp_path):
    with pytest.raises(ValueError, match="unknown arm 'Equiv'"):
        compare("ppo", "CartPole-v1", 1, 1000, 1, ["Equiv"], tmp_path)
    with pytest.raises(UserError, match="the mirror-loss arm is for ppo, a2c, sac, ppo_lstm only, not td3"):
        compare("td3", "InvertedPendulum-v5", 1, 1000, 1, ["EquivMlpPolicy", "mirror-loss"], tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_arms_per_algorithm(tmp_path):
    rollout = "'sb3_equivariant.buffers.SymmetricRolloutBuffer'"
    replay = "'sb3_equivariant.buffers.SymmetricReplayBuffer'"
    for algo in ("ppo", "a2c"):
        assert arm_changes("augmented", {}, algo) == {"policy": "'MlpPolicy'", "rollout_buffer_class": rollout}
    for algo in ("sac", "td3", "tqc", "crossq"):
        assert arm_changes("augmented", {}, algo) == {"policy": "'MlpPolicy'", "replay_buffer_class": replay}
    for algo in ("ppo", "a2c", "sac"):
        assert arm_changes("mirror-loss", {}, algo) == {"policy": "'MirrorLossMlpPolicy'"}
    with pytest.raises(UserError, match=r"^the mirror-loss arm is for ppo, a2c, sac, ppo_lstm only, not td3$"):
        arm_changes("mirror-loss", {}, "td3")
    with pytest.raises(UserError, match=r"the augmented arm is for ppo, a2c, .* only, not ars"):
        arm_changes("augmented", {}, "ars")  # it keeps no buffer
    entry = {"policy_kwargs": "dict(net_arch=[64, 64])"}
    for algo in ("ppo", "sac"):  # every arm keeps the entry's hidden units
        forms = [arm for arm, kind in ARMS.items() if kind.form(algo) is not None]
        assert all("policy_kwargs" not in arm_changes(arm, entry, algo) for arm in forms)
    kwargs = arm_changes("EquivMlpPolicy:Reacher-v5/C8", entry, "sac")["policy_kwargs"]
    assert eval(kwargs) == {"net_arch": [64, 64], "group": "Reacher-v5/C8"}
    runs = ZooRuns(
        settings=ZooSettings(
            algo="ppo", env_id="CartPole-v1", seeds=1, timesteps=1000, jobs=1, eval_freq=500, eval_episodes=2
        ),
        conf=tmp_path / "c.yml",
        entry={},
        overrides={},
        arms={"augmented": parse_arm("augmented")},
        changes={"augmented": arm_changes("augmented", {}, "ppo")},
        threshold=None,
    )
    line = runs.command(Run("augmented", 0, tmp_path))
    assert line[1:3] == ["-m", "sb3_equivariant.experiments.zoo_train"]
    assert f"rollout_buffer_class:{rollout}" in line


def test_compare_refuses_an_arm_the_algorithm_lacks_in_one_line(tmp_path):
    done = subprocess.run([sys.executable, "-m", "sb3_equivariant.cli", "compare", "--algo", "td3", "--env", ENV,
                           "--policies", "EquivMlpPolicy,mirror-loss"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert done.stderr == "sb3-equivariant compare: error: the mirror-loss arm is for ppo, a2c, sac, ppo_lstm only, not td3\n"
    assert list(tmp_path.iterdir()) == []


def test_arm_options_for_the_clock_and_the_relaxed_weight():
    assert parse_arm("relaxed=0.1+clock=1.2@96x96").__dict__ == dict(
        name="relaxed=0.1+clock=1.2@96x96", kind=ARMS["relaxed"], group="", widths=(96, 96), clock=1.2, weight=0.1
    )
    changes = arm_changes("augmented+clock", {}, "ppo")
    assert eval(changes["env_wrapper"]) == [{"sb3_equivariant.wrappers.GaitClock": {"period": DEFAULT_PERIOD}}]
    entry = {"env_wrapper": "rl_zoo3.wrappers.TimeFeatureWrapper", "policy_kwargs": "dict(net_arch=[64])"}
    changes = arm_changes("EquivMlpPolicy:Walker2d-v5+clock=0.4", entry, "ppo")
    assert eval(changes["env_wrapper"]) == [entry["env_wrapper"], {"sb3_equivariant.wrappers.GaitClock": {"period": 0.4}}]
    assert eval(changes["policy_kwargs"]) == dict(net_arch=[64], group="Walker2d-v5+clock")
    for arm, message in (
        ("MlpPolicy=1", "only the relaxed arm takes a weight"),
        ("MlpPolicy+clock=0", "must be positive"),
        ("relaxed=-1", "must be a number >= 0"),
        ("MlpPolicy+clocks", r"write \+clock or \+clock=PERIOD"),
        ("mirror-loss:Ant-v5", "only EquivMlpPolicy and relaxed arms take a group"),
    ):
        with pytest.raises(ValueError, match=message):
            parse_arm(arm)


def test_arms_on_an_image_entry_train_the_cnn_policies_with_one_cnn():
    entry = {"policy": "EquivCnnPolicy", "policy_kwargs": "dict(normalize_images=False)"}
    from sb3_equivariant.policies.cnn_features import EquivCnnExtractor

    assert arm_changes("EquivMlpPolicy", entry, "ppo") == {"policy": "'EquivCnnPolicy'"}
    for arm, extra in (
        ("MlpPolicy", {}),
        ("augmented", {"rollout_buffer_class": "'sb3_equivariant.buffers.SymmetricRolloutBuffer'"}),
    ):
        changes = arm_changes(arm, entry, "ppo")
        assert changes["policy"] == "'CnnPolicy'" and {k: changes[k] for k in extra} == extra
        assert eval(changes["policy_kwargs"]) == {"normalize_images": False, "features_extractor_class": EquivCnnExtractor}
    replay = arm_changes("augmented", entry, "dqn")
    assert replay["replay_buffer_class"] == "'sb3_equivariant.buffers.SymmetricReplayBuffer'"
    with pytest.raises(UserError, match=r"has image observations .* no form of MirrorLossMlpPolicy for them"):
        arm_changes("mirror-loss", entry, "ppo")

"""
The kinds of arm as registered objects: one definition gives an arm's name and options, its changes per algorithm
(from the algorithm's entry), the group it needs, and the line the help, the docs table and ``compare``'s docstring
show; a comparison parses its arms once and passes them on; groups are found with ``find_group``.
"""

import os
from pathlib import Path
from unittest import mock

import pytest

from sb3_equivariant.cli import build_parser
from sb3_equivariant.errors import UserError
from sb3_equivariant.experiments import arms as arms_module
from sb3_equivariant.experiments import zoo
from sb3_equivariant.experiments.arms import (
    ARMS,
    ArmKind,
    arm_changes,
    arm_group,
    arms_table,
    check_arm_groups,
    measured_group,
    parse_arm,
    register_arm,
)
from sb3_equivariant.experiments.compare import compare
from sb3_equivariant.experiments.runs import Run
from sb3_equivariant.groups import find_group, get_group

ROOT = Path(__file__).resolve().parent.parent
MIRROR_LOSS_AUGMENTED = ArmKind(
    "augmented-mirror-loss", "MirrorLossMlpPolicy trained on every transition and its group images", "MirrorLossMlpPolicy",
    augmented=True,
)  # fmt: skip


@pytest.fixture
def registered(monkeypatch):
    """A kind of arm registered for one test (``ARMS`` as it was afterwards)."""
    monkeypatch.setattr(arms_module, "ARMS", dict(ARMS))
    register_arm(MIRROR_LOSS_AUGMENTED)
    return MIRROR_LOSS_AUGMENTED


def test_a_registered_arm_is_parsed_changed_refused_and_described_from_its_one_definition(registered):
    arm = parse_arm("augmented-mirror-loss@8x8")
    assert arm.kind is registered and arm.widths == (8, 8)
    assert arm_changes(arm, {}, "sac") == {
        "policy": "'MirrorLossMlpPolicy'",
        "replay_buffer_class": "'sb3_equivariant.buffers.SymmetricReplayBuffer'",
        "policy_kwargs": "{**dict(), **{'net_arch': [8, 8]}}",
    }
    assert arm_changes(arm, {}, "ppo")["rollout_buffer_class"] == "'sb3_equivariant.buffers.SymmetricRolloutBuffer'"
    with pytest.raises(UserError, match=r"^the augmented-mirror-loss arm is for ppo, a2c, sac, ppo_lstm only, not td3$"):
        arm_changes(arm, {}, "td3")  # TD3's entry has no MirrorLossMlpPolicy
    with pytest.raises(UserError, match="only EquivMlpPolicy and relaxed arms take a group"):
        parse_arm("augmented-mirror-loss:CartPole-v1")
    with pytest.raises(UserError, match=r"choose among EquivMlpPolicy, .*, relaxed, augmented-mirror-loss, with :GROUP"):
        parse_arm("augmented-mirrorloss")
    assert measured_group(arm, "CartPole-v1") == "CartPole-v1" and arm_group(arm, "CartPole-v1") is None
    assert "| `augmented-mirror-loss` | MirrorLossMlpPolicy trained on every transition" in arms_table()
    assert "augmented-mirror-loss: MirrorLossMlpPolicy trained" in " ".join(compare_help().split())
    with pytest.raises(ValueError, match="already registered"):
        register_arm(registered)
    with pytest.raises(ValueError, match="without = : "):
        register_arm(ArmKind("mirror:loss", "", "MlpPolicy"))


def compare_help() -> str:
    """The help of compare, unwrapped (argparse would break a hyphenated arm name at its hyphen)."""
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    with mock.patch.dict(os.environ, {"COLUMNS": "100000"}):
        return sub.choices["compare"].format_help()


def test_every_kind_is_in_the_help_the_docs_table_and_compares_docstring():
    help_text = " ".join(compare_help().split())
    for kind in ARMS.values():
        assert f"{kind.name}: " in help_text or f"{kind.name} or " in help_text, kind.name
        assert f"``{kind.name}``: " in compare.__doc__, kind.name
    assert "relaxed or relaxed=WEIGHT or relaxed:GROUP" in help_text
    page = (ROOT / "docs" / "guides" / "compare.md").read_text()
    assert arms_table() in page, "paste sb3_equivariant.experiments.arms.arms_table() into the Arms table of the page"


def test_an_arm_the_algorithm_has_no_policy_for_is_refused_from_the_algorithm_entry():
    with pytest.raises(UserError, match=r"^the relaxed arm is for ppo, a2c, sac, td3, ddpg, trpo only, not dqn$"):
        arm_changes("relaxed", {}, "dqn")
    assert arm_changes("MlpPolicy", {}, "her") == {"policy": "'MlpPolicy'"}  # every algorithm has its own


def test_a_comparison_parses_each_arm_once_and_passes_the_arms_on(monkeypatch, tmp_path):
    calls = []
    parse = arms_module.parse_arm
    monkeypatch.setattr(arms_module, "parse_arm", lambda text: calls.append(text) or parse(text))
    settings = zoo.ZooSettings(
        algo="ppo", env_id="CartPole-v1", seeds=1, timesteps=1000, jobs=1, eval_freq=500, eval_episodes=1
    )
    runs = zoo.prepare(settings, ["EquivMlpPolicy@8x8", "MlpPolicy"])
    runs.folder_settings("compare")
    runs.command(Run("MlpPolicy", 0, tmp_path))
    assert calls == ["EquivMlpPolicy@8x8", "MlpPolicy"]
    assert runs.arms["EquivMlpPolicy@8x8"].kind is ARMS["EquivMlpPolicy"]


def test_groups_are_found_with_their_clock(tmp_path):
    """``find_group`` finds ``NAME+clock`` groups, which ``list_groups`` does not list."""
    clocked = "InvertedPendulum-v5+clock"
    settings = zoo.ZooSettings(algo="ppo", env_id=clocked, seeds=1, timesteps=1000, jobs=1, eval_freq=500, eval_episodes=1)
    runs = zoo.ZooRuns(settings=settings, conf=tmp_path / "c.yml", entry={}, overrides={}, arms={}, changes={}, threshold=None)
    assert runs.folder_settings("compare")["group"] == find_group(clocked).to_record()
    assert runs.folder_settings("compare")["group"]["name"] == get_group(clocked).name
    assert measured_group("MlpPolicy+clock", "InvertedPendulum-v5") == clocked
    assert measured_group("MlpPolicy", "MountainCar-v0") is None  # a plain arm on an env without a group
    check_arm_groups([parse_arm("EquivMlpPolicy+clock")], "InvertedPendulum-v5")
    with pytest.raises(UserError, match="needs a symmetry group, and none is registered as 'MountainCar-v0'"):
        check_arm_groups([parse_arm("augmented")], "MountainCar-v0")

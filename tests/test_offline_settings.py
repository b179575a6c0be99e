"""
The offline commands' settings: what ``collect`` and ``dt-train`` are asked to do, checked once where they are made,
and the group ``dt-train`` measures a model's equivariance error to.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from sb3_equivariant.cli import _dt_changes, build_parser, main
from sb3_equivariant.errors import UserError
from sb3_equivariant.experiments.runs import Run
from sb3_equivariant.groups import GroupSpec, get_group
from sb3_equivariant.offline import collect as collect_module
from sb3_equivariant.offline.collect import CollectSettings, collect
from sb3_equivariant.offline.compare import dt_command
from sb3_equivariant.offline.config import DEFAULTS, HELP, LIMITS, DTChanges, DTSettings, as_changes, dt_entry
from sb3_equivariant.offline.train import measured_group


# ------------------------------------------------------------------------------------------------ collect settings
@pytest.mark.parametrize(
    ("quality", "episodes", "options", "message"),
    [
        ("best", 2, {}, "unknown quality 'best'; expected one of expert, medium, random, medium-expert"),
        ("expert", 0, {}, "episodes must be a positive integer, not 0"),
        ("expert", 2, {"ref_episodes": 0}, "ref_episodes must be a positive integer, not 0"),
        ("medium", 2, {"medium_timesteps": 0}, "medium_timesteps must be a positive integer, not 0"),
        ("medium-expert", 1, {}, "a medium-expert dataset needs at least 2 (half medium, half expert)"),
        ("expert", 2, {"name": "x"}, "'x' is not a Minari dataset id: write (namespace/)name-vN"),
    ],
)
def test_collect_settings_are_checked_when_made(quality, episodes, options, message):
    options = {"name": "test/x-v0", **options}
    with pytest.raises(UserError) as error:
        CollectSettings("CartPole-v1", "ppo", quality, episodes, **options)
    assert message in str(error.value)


def test_collect_takes_keyword_arguments_and_the_cli_builds_the_same_settings(monkeypatch, tmp_path):
    made = []
    monkeypatch.setattr(collect_module, "collect_dataset", lambda settings: made.append(settings) or tmp_path)
    assert collect("CartPole-v1", "ppo", "medium", 4, "test/x-v0", seed=3, medium_timesteps=512) == tmp_path
    main(["collect", "--env", "CartPole-v1", "--algo", "ppo", "--quality", "medium", "--episodes", "4", "--name",
          "test/x-v0", "--seed", "3", "--medium-timesteps", "512"])  # fmt: skip
    assert made[0] == made[1] == CollectSettings("CartPole-v1", "ppo", "medium", 4, "test/x-v0", seed=3, medium_timesteps=512)
    defaults = made[0].ref_episodes, made[0].policy, made[0].model, made[0].allow_below_threshold
    assert defaults == (20, "MlpPolicy", None, False)
    with pytest.raises(TypeError):
        CollectSettings("CartPole-v1", "ppo", "medium", 4, "test/x-v0", None)  # type: ignore[misc]  # the options are keywords
    with pytest.raises(dataclasses.FrozenInstanceError):
        made[0].episodes = 5  # type: ignore[misc]


# ------------------------------------------------------------------------------------------------ DT settings
def test_dt_settings_are_the_defaults_then_the_yaml_entry_then_the_users_changes(tmp_path):
    conf = tmp_path / "dt.yml"
    conf.write_text("CartPole-v1:\n  hidden: 64\n  batch_size: 32\n  threshold: 475\n  collect:\n    threshold: 40\n")
    settings = DTSettings.for_env("CartPole-v1", conf, DTChanges({"batch_size": 8.0, "eval_freq": None}))
    assert settings.to_dict() == {**DEFAULTS, "hidden": 64, "batch_size": 8, "threshold": 475}
    assert list(settings.to_dict()) == list(DEFAULTS)  # the order of result.json's settings
    assert type(settings.batch_size) is int  # an integer setting given as 8.0
    assert DTSettings.for_env("CartPole-v1", conf) == DTSettings(hidden=64, batch_size=32, threshold=475)
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.hidden = 32  # type: ignore[misc]
    assert settings.max_timestep is None and DTSettings(timestep_embedding=True).max_timestep == DEFAULTS["max_episode_steps"]


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"hidden": 0}, "hidden must be an integer > 0, not 0"),
        ({"dropout": 1}, "dropout must be a finite number in [0, 1), not 1"),
        ({"batch_size": 1.5}, "batch_size must be an integer > 0, not 1.5"),
        ({"warmup_steps": -1}, "warmup_steps must be an integer >= 0, not -1"),
        ({"learning_rate": float("nan")}, "learning_rate must be a finite number > 0, not nan"),
        ({"hiden": 64}, "unknown DT settings ['hiden']; known: hidden, n_layers"),
    ],
)
def test_dt_changes_are_checked_when_made(values, message):
    with pytest.raises(UserError) as error:
        DTChanges(values)
    assert message in str(error.value)


def test_dt_settings_are_checked_when_made_from_a_yaml_entry(tmp_path):
    conf = tmp_path / "dt.yml"
    conf.write_text("CartPole-v1:\n  context: 0\n")
    with pytest.raises(UserError, match=r"context must be an integer > 0, not 0"):
        DTSettings.for_env("CartPole-v1", conf)
    conf.write_text("CartPole-v1:\n  hidden:\n")  # a setting without a value
    with pytest.raises(UserError, match=r"hidden must be an integer > 0, not None"):
        DTSettings.for_env("CartPole-v1", conf)
    conf.write_text("CartPole-v1:\n  hiden: 64\n")
    with pytest.raises(UserError, match=r"unknown DT settings \['hiden'\] for CartPole-v1"):
        DTSettings.for_env("CartPole-v1", conf)
    assert DTSettings(target_return=None).target_return is None  # a setting whose default is None


def test_dt_changes_come_from_the_command_line_or_keyword_arguments_not_both():
    args = build_parser().parse_args(["dt-train", "--dataset", "d", "--hidden", "32", "--timestep-embedding"])
    changes = _dt_changes(args)
    assert dict(changes.values) == {"hidden": 32, "timestep_embedding": True}  # the options not given are left out
    assert as_changes(None, {"hidden": 32.0, "timestep_embedding": True, "eval_freq": None}) == changes
    assert as_changes(changes, {}) is changes
    with pytest.raises(TypeError, match="given twice"):
        as_changes(changes, {"hidden": 16})


def test_dt_compare_passes_the_users_changes_to_each_run():
    changes = DTChanges({"hidden": 16, "learning_rate": 1e-3, "timestep_embedding": True, "threshold": None})
    command = dt_command(Run("dt", 3, Path("out")), "test/x-v0", 40, None, changes)
    assert command[command.index("--threads") + 2 :] == ["--hidden", "16", "--learning-rate", "0.001", "--timestep-embedding"]
    assert DTChanges({"timestep_embedding": False}).options() == []  # the flag's absence


def test_every_dt_setting_has_a_limit_or_is_a_flag_and_help():
    for name, default in DEFAULTS.items():
        assert HELP[name] and (name in LIMITS or isinstance(default, bool)), name
        assert f":param {name}: " in (DTSettings.__doc__ or ""), name


# ------------------------------------------------------------------------------------------------ the measured group
def test_dt_train_measures_the_group_of_a_name_with_a_gait_clock():
    clocked = measured_group("InvertedPendulum-v5+clock")
    assert isinstance(clocked, GroupSpec) and clocked is get_group("InvertedPendulum-v5+clock")
    assert clocked.obs_dim == get_group("InvertedPendulum-v5").obs_dim + 2  # the clock's (cos, sin)


def test_dt_train_measures_a_registered_finite_group_and_nothing_else():
    assert measured_group("CartPole-v1") is get_group("CartPole-v1")
    assert measured_group("Reacher-v5/C8") is get_group("Reacher-v5/C8")
    assert measured_group("Reacher-v5/SO2") is None  # the continuous rotation group: no finite group to transform by
    assert measured_group("NoSuchEnv-v0") is None


@pytest.mark.parametrize(
    "text, message",
    [
        ("- 1\n- 2\n", "is not a DT YAML file: it must map env ids"),
        ("Pendulum-v1:\n  lr: 0.1\n", "has no entry for CartPole-v1; it has Pendulum-v1"),
        ("CartPole-v1: 3\n", "entry for CartPole-v1 is not a mapping"),
        ("a: [1\n", "is not a readable YAML file"),
    ],
    ids=["not a mapping", "no entry", "entry not a mapping", "not YAML"],
)
def test_a_bad_dt_yaml_file_is_a_user_error_naming_it(tmp_path, text, message):
    conf = tmp_path / "dt.yml"
    conf.write_text(text)
    with pytest.raises(UserError, match=message):
        dt_entry("CartPole-v1", conf)
    with pytest.raises(UserError, match="no YAML file"):
        dt_entry("CartPole-v1", tmp_path / "missing.yml")

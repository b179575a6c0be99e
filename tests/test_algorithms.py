"""
The algorithm registry: one entry per rl_zoo3 algorithm, which the policy names, metrics, export, the arms and the
YAML files read; a name it does not hold, and what an algorithm does not support yet, are clear errors.
"""

import importlib

import numpy as np
import pytest
from stable_baselines3 import DQN, PPO, SAC

import sb3_equivariant  # noqa: F401
from sb3_equivariant.algorithms import ALGORITHMS, Algorithm, algorithm_of, get_algorithm, register_algorithm
from sb3_equivariant.errors import UserError
from sb3_equivariant.experiments.arms import arm_changes
from sb3_equivariant.export import export_actor
from sb3_equivariant.files import package_file
from sb3_equivariant.metrics import policy_equivariance_error, q_invariance_error, value_invariance_error

OBS = np.random.default_rng(0).normal(size=(8, 4)).astype(np.float32)


def test_an_unknown_name_is_refused_with_the_closest_one():
    assert get_algorithm("ppo").on_policy and not get_algorithm("sac").on_policy
    with pytest.raises(UserError, match=r"^unknown algorithm 'ppp'; did you mean ppo\? The package knows ppo, a2c, "):
        get_algorithm("ppp")


def test_the_policy_names_are_the_registrys():
    for algorithm in ALGORITHMS.values():
        aliases = algorithm.algorithm_class().policy_aliases
        for alias, path in algorithm.policies.items():
            module, _, name = path.partition(":")
            assert aliases[alias] is getattr(importlib.import_module(module), name), (algorithm.name, alias)
        ours = {a for a, cls in aliases.items() if cls.__module__.startswith("sb3_equivariant")}
        assert ours == set(algorithm.policies), algorithm.name


def test_the_yaml_files_are_the_registrys():
    files = sorted(p.stem for p in package_file("ppo.yml").parent.glob("*.yml") if p.stem != "dt")
    assert sorted(a.name for a in ALGORITHMS.values() if a.yaml) == files
    assert all(package_file(a.yaml).is_file() for a in ALGORITHMS.values() if a.yaml)


def test_a_model_is_found_by_its_class():
    assert algorithm_of(PPO("MlpPolicy", "CartPole-v1")).name == "ppo"
    from stable_baselines3 import DDPG

    assert algorithm_of(DDPG("MlpPolicy", "InvertedPendulum-v5")).name == "ddpg"  # DDPG is a TD3 subclass


def test_a_q_network_is_measured_and_its_greedy_policy_exported(tmp_path):
    model = DQN("MlpPolicy", "CartPole-v1", learning_starts=0, policy_kwargs={"net_arch": [8]})
    assert 0 < policy_equivariance_error(model, OBS) < float("inf")  # its Q-values, permuted with the actions
    errors = export_actor(model, tmp_path / "actor.pt", "torchscript")
    assert errors["predict_error"] == 0.0
    assert arm_changes("augmented", {}, "dqn")["replay_buffer_class"]  # training it is supported


def test_a_recurrent_model_is_measured_through_time_and_its_arms_spelt_its_own_way():
    import rl_zoo3.import_envs  # noqa: F401
    from sb3_contrib import RecurrentPPO

    model = RecurrentPPO("MlpLstmPolicy", "CartPoleNoVel-v1", n_steps=8, policy_kwargs={"lstm_hidden_size": 8})
    assert 0 < policy_equivariance_error(model, OBS) < float("inf")  # one sequence, from the zero state
    assert arm_changes("MlpPolicy", {}, "ppo_lstm") == {"policy": "'MlpLstmPolicy'"}
    assert arm_changes("EquivMlpPolicy", {}, "ppo_lstm") == {"policy": "'EquivMlpLstmPolicy'"}


class UnexportedPPO(PPO):
    """An algorithm of a user's own, registered without an export."""


def test_an_algorithm_that_exports_nothing_is_refused_in_one_line(tmp_path):
    register_algorithm(Algorithm("unexported", __name__, "UnexportedPPO", on_policy=True, unsupported="not tried"))
    try:
        model = UnexportedPPO("MlpPolicy", "CartPole-v1", n_steps=64, policy_kwargs={"net_arch": [8]})
        with pytest.raises(UserError, match=r"^algorithm unexported: exporting its actor is not supported yet \(not tried\)"):
            export_actor(model, tmp_path / "actor.pt", "torchscript")
        assert not (tmp_path / "actor.pt").exists()
    finally:
        ALGORITHMS.pop("unexported")


def test_values_and_q_values_are_measured_where_the_algorithm_has_them():
    sac = SAC("MlpPolicy", "InvertedPendulum-v5", policy_kwargs={"net_arch": [8]})
    with pytest.raises(UserError, match=r"^algorithm sac: its models have no state values"):
        value_invariance_error(sac, OBS)
    ppo = PPO("MlpPolicy", "CartPole-v1", policy_kwargs={"net_arch": [8]})
    with pytest.raises(UserError, match=r"^algorithm ppo: its models have no Q-values"):
        q_invariance_error(ppo, OBS, np.zeros((8, 1), dtype=np.float32))

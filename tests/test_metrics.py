"""
The equivariance metrics: zero for equivariant models and not for plain ones, on- and off-policy, and the group
they measure against.
"""

import numpy as np
import pytest
from sb3_contrib import TQC
from stable_baselines3 import A2C, PPO, SAC, TD3

import sb3_equivariant  # noqa: F401
from sb3_equivariant.groups import get_group
from sb3_equivariant.metrics import model_group, policy_equivariance_error, q_invariance_error, value_invariance_error


@pytest.mark.parametrize("env_id", ["CartPole-v1", "InvertedPendulum-v5"])
def test_errors_zero_for_equivariant_and_not_for_plain(env_id):
    obs = np.random.default_rng(0).normal(size=(200, 4)).astype(np.float32)
    equiv = PPO("EquivMlpPolicy", env_id, seed=0)
    plain = PPO("MlpPolicy", env_id, seed=0, n_steps=256, batch_size=64, n_epochs=2)
    # at initialisation SB3's tanh MLP has zero biases, so it is an odd function: mirror-equivariant by accident for
    # F = -I (the logits negate, which swaps two-action probabilities); training gives it biases and breaks that
    plain.learn(512)
    equiv.learn(512)
    assert policy_equivariance_error(equiv, obs) < 1e-6
    assert value_invariance_error(equiv, obs) < 1e-6
    assert policy_equivariance_error(plain, obs) > 1e-6  # small only because the policy head starts at gain 0.01
    assert value_invariance_error(plain, obs) > 1e-2


def test_group_lookup_for_plain_models():
    plain = A2C("MlpPolicy", "CartPole-v1")
    assert model_group(plain) is get_group("CartPole-v1")  # from the env id
    assert model_group(plain, "InvertedPendulum-v5") is get_group("InvertedPendulum-v5")
    with pytest.raises(ValueError, match=r"no group is registered for 'MountainCar-v0'\. Registered: .*Pass group="):
        model_group(A2C("MlpPolicy", "MountainCar-v0"))


def test_identity_element_counts_in_the_mean():
    # the policy error averages over all |G| elements; the identity contributes 0, the mirror the rest
    obs = np.random.default_rng(1).normal(size=(50, 4)).astype(np.float32)
    plain = PPO("MlpPolicy", "CartPole-v1", seed=0, n_steps=256, batch_size=64, n_epochs=2).learn(512)
    probs = plain.policy.get_distribution(plain.policy.obs_to_tensor(obs)[0]).distribution.probs.detach().numpy()
    mirrored = plain.policy.get_distribution(plain.policy.obs_to_tensor(-obs)[0]).distribution.probs.detach().numpy()
    expected = np.abs(mirrored - probs[:, ::-1]).mean() / 2
    assert expected > 0
    assert policy_equivariance_error(plain, obs) == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("algo", [TD3, SAC, TQC], ids=lambda a: a.__name__)
def test_off_policy_errors_zero_for_equivariant_and_not_for_plain(algo):
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(200, 4)).astype(np.float32)
    actions = rng.uniform(-1, 1, size=(200, 1)).astype(np.float32)
    small = dict(learning_starts=100, policy_kwargs=dict(net_arch=[32, 32]), seed=0)
    equiv = algo("EquivMlpPolicy", "InvertedPendulum-v5", **small).learn(300)
    plain = algo("MlpPolicy", "InvertedPendulum-v5", **small).learn(300)
    assert policy_equivariance_error(equiv, obs) < 1e-6
    assert q_invariance_error(equiv, obs, actions) < 1e-5
    assert policy_equivariance_error(plain, obs) > 1e-3
    assert q_invariance_error(plain, obs, actions) > 1e-3

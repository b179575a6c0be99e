"""sb3-contrib's TRPO and ARS with the package's policies: exact after their own updates, measured, exported, compared."""

import subprocess
import sys

import numpy as np
import pytest
import torch as th
from policy_checks import assert_actor_critic_exact
from sb3_contrib import ARS, TRPO

import sb3_equivariant  # noqa: F401  (registers the policy names)
from sb3_equivariant.callbacks import CumulativeReturnCallback, EquivarianceCallback, StepRecorder
from sb3_equivariant.experiments.arms import ARMS
from sb3_equivariant.export import export_actor
from sb3_equivariant.metrics import policy_equivariance_error


def states(model, n: int = 64) -> np.ndarray:
    return (np.random.default_rng(1).normal(size=(n, model.observation_space.shape[0])) * 2).astype(np.float32)


def coefficients(model) -> th.Tensor:
    return th.nn.utils.parameters_to_vector(model.policy.parameters()).detach().clone()


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Pendulum-v1"])
def test_trpo_stays_exact_through_its_line_search_and_a_reload(env_id, tmp_path):
    model = TRPO("EquivMlpPolicy", env_id, n_steps=128, batch_size=64, policy_kwargs={"net_arch": [16, 16]}, seed=0)
    obs = states(model)
    assert_actor_critic_exact(model, obs)
    before = coefficients(model)
    model.learn(512)
    assert not th.equal(coefficients(model), before)  # the natural-gradient steps moved the coefficients
    assert_actor_critic_exact(model, obs)
    model.save(tmp_path / "trpo")
    loaded = TRPO.load(tmp_path / "trpo")
    assert_actor_critic_exact(loaded, obs)
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


def test_plain_trpo_is_measured_as_not_equivariant():
    # Pendulum's mirror is no sign flip of the whole observation, for which an odd network at init would be exact
    model = TRPO("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=64, seed=0)
    assert policy_equivariance_error(model, states(model)) > 1e-4


def ars(policy: str, env_id: str, **kwargs):
    return ARS(policy, env_id, n_delta=2, zero_policy=False, seed=0, **kwargs)


ARS_CASES = {
    "mlp-Pendulum": ("EquivMlpPolicy", "Pendulum-v1", {"policy_kwargs": {"net_arch": [16]}}),
    "linear-Pendulum": ("EquivLinearPolicy", "Pendulum-v1", {}),
    "mlp-CartPole": ("EquivMlpPolicy", "CartPole-v1", {"policy_kwargs": {"net_arch": [8], "with_bias": False}}),
}


@pytest.mark.parametrize("case", list(ARS_CASES))
def test_every_ars_candidate_and_update_is_exact(case, tmp_path):
    policy, env_id, kwargs = ARS_CASES[case]
    model = ars(policy, env_id, **kwargs)
    obs = states(model)
    assert policy_equivariance_error(model, obs) < 1e-6
    before = coefficients(model)
    model.learn(1200)
    assert not th.equal(coefficients(model), before)
    # candidates are the weights plus or minus any perturbation of the free coefficients
    candidate = model.policy
    candidate.load_from_vector((before + th.randn_like(before)).numpy())
    assert policy_equivariance_error(model, obs) < 1e-6
    model.save(tmp_path / "ars")
    loaded = ARS.load(tmp_path / "ars")
    assert type(loaded.policy) is type(model.policy)
    assert loaded.policy.squash_output == model.policy.squash_output
    assert np.array_equal(loaded.predict(obs)[0], model.predict(obs)[0])
    assert policy_equivariance_error(loaded, obs, group=model.policy.group_spec) < 1e-6


def test_plain_ars_is_measured_as_not_equivariant():
    model = ars("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [16]})
    assert policy_equivariance_error(model, states(model)) > 1e-3


def test_the_callbacks_see_ars_steps_through_one_recorder():
    model = ars("EquivMlpPolicy", "CartPole-v1", policy_kwargs={"net_arch": []})
    equivariance, returns = EquivarianceCallback(eval_freq=100, n_states=64), CumulativeReturnCallback(threshold=10)
    model.learn(1000, callback=[equivariance, returns])
    assert isinstance(model.env, StepRecorder) and not isinstance(model.env.venv, StepRecorder)
    assert len(model.env.states) == 64
    assert equivariance.history and all(row["policy"] < 1e-6 for row in equivariance.history)
    assert len(returns.returns) >= 5 and returns.threshold_timestep is not None


@pytest.mark.parametrize("case", ["mlp-Pendulum", "linear-Pendulum", "mlp-CartPole"])
def test_ars_policies_export_as_predict_gives_them(case, tmp_path):
    policy, env_id, kwargs = ARS_CASES[case]
    errors = export_actor(ars(policy, env_id, **kwargs), tmp_path / "actor.onnx", "onnx")
    assert errors["predict_error"] < 1e-5 and errors["equivariance_error"] < 1e-5


def test_trpo_exports_its_deterministic_actor(tmp_path):
    model = TRPO("EquivMlpPolicy", "Pendulum-v1", n_steps=64, batch_size=64, policy_kwargs={"net_arch": [16]}, seed=0)
    errors = export_actor(model, tmp_path / "actor.pt", "torchscript")
    assert errors["predict_error"] < 1e-5 and errors["equivariance_error"] < 1e-5


def test_ars_has_no_augmented_arm_and_trpo_has_one():
    assert ARMS["augmented"].form("ars") is None
    assert ARMS["augmented"].form("trpo") == {
        "policy": "'MlpPolicy'",
        "rollout_buffer_class": "'sb3_equivariant.buffers.SymmetricRolloutBuffer'",
    }


@pytest.mark.parametrize("module", ["ars", "crossq", "maskable", "qrdqn", "recurrent", "tqc"])
def test_importing_one_contrib_policy_module_first_registers_every_name(module):
    code = (
        f"import sb3_equivariant.policies.{module}\n"
        "from sb3_contrib import ARS, QRDQN, TQC, TRPO, CrossQ, MaskablePPO, RecurrentPPO\n"
        "names = [a.policy_aliases for a in (ARS, QRDQN, TQC, TRPO, CrossQ, MaskablePPO)]\n"
        "assert all('EquivMlpPolicy' in n for n in names), names\n"
        "assert 'EquivLinearPolicy' in ARS.policy_aliases and 'EquivMlpLstmPolicy' in RecurrentPPO.policy_aliases\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr

"""
Every way SB3 and PyTorch touch a policy keeps it exact to its current weights: weight writes that bypass the
optimiser, policy and actor files, model files that carry their group and the policy kwargs they were trained with,
frame stacks, the spaces and sizes a policy refuses, and the wrappers that break a symmetry.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from policy_checks import ALGOS, make
from sb3_contrib import TQC
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.vec_env import DummyVecEnv

import sb3_equivariant  # noqa: F401
from sb3_equivariant.groups import GroupSpec, get_group, register_group
from sb3_equivariant.groups import registry as registry_module
from sb3_equivariant.metrics import policy_equivariance_error
from sb3_equivariant.vec_normalize import SymmetricVecNormalize


def observations(model, n: int = 200) -> np.ndarray:
    rng = np.random.default_rng(1)
    return rng.normal(size=(n, *model.observation_space.shape)).astype(np.float32)


def fresh_predictions(policy, obs: np.ndarray) -> np.ndarray:
    """What a policy built anew from the current weights predicts (no cache of the old one can take part)."""
    rebuilt = type(policy)(**policy._get_constructor_parameters())
    rebuilt.load_state_dict(policy.state_dict())
    return rebuilt.predict(obs, deterministic=True)[0]


WRITES = {
    "load_from_vector": lambda p, v: p.load_from_vector(v),
    "vector_to_parameters": lambda p, v: th.nn.utils.vector_to_parameters(th.as_tensor(v), p.parameters()),
    "data.copy_": lambda p, v: [q.data.copy_(t) for q, t in zip(p.parameters(), _split(p, v))],
    "data =": lambda p, v: [setattr(q, "data", t.clone()) for q, t in zip(p.parameters(), _split(p, v))],
}


def _split(policy, vector: np.ndarray) -> list[th.Tensor]:
    sizes = [q.numel() for q in policy.parameters()]
    return [th.as_tensor(c).view_as(q) for c, q in zip(np.split(vector, np.cumsum(sizes)[:-1]), policy.parameters())]


@pytest.mark.parametrize("write", list(WRITES))
@pytest.mark.parametrize("name", list(ALGOS))
def test_predict_follows_every_weight_write(name, write):
    model = make(name)
    policy, obs = model.policy, observations(model)
    before = model.predict(obs, deterministic=True)[0]  # fills the weight cache
    vector = policy.parameters_to_vector()
    new = (vector + np.random.default_rng(2).normal(size=vector.shape) * 0.5).astype(np.float32)
    WRITES[write](policy, new)
    after = model.predict(obs, deterministic=True)[0]
    assert not np.array_equal(after, before)  # the write changed what the policy does
    assert np.array_equal(after, fresh_predictions(policy, obs))
    assert policy_equivariance_error(model, obs) < 1e-5


@pytest.mark.parametrize("name", list(ALGOS))
def test_policy_and_actor_files_round_trip(name, tmp_path):
    model = make(name)
    model.learn(64 if name in ("PPO", "A2C") else 100)
    obs = observations(model)
    expected = model.predict(obs, deterministic=True)[0]
    model.policy.save(tmp_path / "policy.pkl")
    loaded = type(model.policy).load(tmp_path / "policy.pkl")
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], expected)
    if hasattr(model, "actor"):
        model.actor.save(tmp_path / "actor.pkl")
        actor = type(model.actor).load(tmp_path / "actor.pkl")
        with th.no_grad():
            assert th.equal(actor._predict(th.as_tensor(obs), True), model.actor._predict(th.as_tensor(obs), True))
        assert actor.group_spec.same_matrices(model.policy.group_spec)


def other_mirror() -> GroupSpec:
    """A group of CartPole's shape that is not CartPole's: it flips only the cart's position and velocity."""
    return GroupSpec([np.eye(4), np.diag([-1.0, -1.0, 1.0, 1.0])], [np.eye(2), np.eye(2)[::-1]], "discrete", "test-mirror")


def test_a_model_file_keeps_its_group_when_the_name_changes_meaning(tmp_path):
    register_group("test-mirror", get_group("CartPole-v1"), overwrite=True)
    try:
        model = PPO("EquivMlpPolicy", "CartPole-v1", seed=0, policy_kwargs={"group": "test-mirror", "net_arch": [16]})
        model.learn(256)
        obs = observations(model)
        probabilities = model.policy.get_distribution(th.as_tensor(obs)).distribution.probs.detach()
        model.save(tmp_path / "model.zip")
        register_group("test-mirror", other_mirror(), overwrite=True)  # the name now means another group
        with pytest.warns(UserWarning, match="differs from the group registered as 'test-mirror'"):
            loaded = PPO.load(tmp_path / "model.zip")
        assert loaded.policy.group_spec.same_matrices(get_group("CartPole-v1"))
        assert th.equal(loaded.policy.get_distribution(th.as_tensor(obs)).distribution.probs.detach(), probabilities)
        del registry_module._REGISTRY["test-mirror"]  # a process where the name is unknown: the record is enough
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            loaded = PPO.load(tmp_path / "model.zip")
        assert th.equal(loaded.policy.get_distribution(th.as_tensor(obs)).distribution.probs.detach(), probabilities)
    finally:
        registry_module._REGISTRY.pop("test-mirror", None)


@pytest.mark.parametrize(
    ("algo", "policy", "extra"),
    [
        (TD3, "EquivMlpPolicy", {}),
        (SAC, "EquivMlpPolicy", {"group": "Pendulum-v1"}),
        (PPO, "EquivMlpPolicy", {}),
        (PPO, "MirrorLossMlpPolicy", {}),
        (TQC, "EquivMlpPolicy", {}),
    ],
)
def test_load_takes_the_policy_kwargs_the_model_was_trained_with(tmp_path, algo, policy, extra):
    """SB3's own large-model round trip, at a small size: ``load(path, env=env, **kwargs)`` with the training kwargs."""
    env = gym.make("Pendulum-v1")
    kwargs = dict(policy_kwargs=dict(net_arch=[64, 64], **extra), device="cpu")
    model = algo(policy, env, **kwargs)
    plain = algo("MlpPolicy", env, policy_kwargs=dict(net_arch=[64, 64]), device="cpu").policy_kwargs
    assert model.policy_kwargs == {**plain, **extra}  # the algorithm's kwargs stay as given (SAC adds use_sde itself)
    model.save(tmp_path / "model.zip")
    loaded = algo.load(tmp_path / "model.zip", env=env, **kwargs)
    obs = np.random.default_rng(0).normal(size=(8, 3)).astype(np.float32)
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    assert loaded.policy.group_spec.same_matrices(model.policy.group_spec)


def test_frame_stacks_get_the_group_over_the_stack():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecFrameStack

    env = VecFrameStack(make_vec_env("CartPole-v1", n_envs=1), 4)
    with pytest.raises(ValueError, match=r"shape \(16,\); if the env stacks 4 frames \(VecFrameStack\(4\)\).*stacked\(4\)"):
        PPO("EquivMlpPolicy", env, policy_kwargs={"group": "CartPole-v1"})  # the group of one frame, given
    stacked = get_group("CartPole-v1").stacked(4)
    assert stacked.obs.matrices.shape == (2, 16, 16) and np.array_equal(stacked.obs.matrices[1], -np.eye(16))
    obs = np.random.default_rng(0).normal(size=(100, 16)).astype(np.float32)
    for group in (stacked, None):  # given, or found for the stack: the env's group over 4 frames
        model = PPO("EquivMlpPolicy", env, n_steps=64, policy_kwargs={"group": group, "net_arch": [16]}, seed=0)
        model.learn(128)
        assert model.policy.group_spec.same_matrices(stacked)
        assert policy_equivariance_error(model, obs) < 1e-6
    assert model.policy.group_record["name"] == "CartPole-v1x4"


@pytest.mark.parametrize(
    ("space", "named"),
    [
        (gym.spaces.MultiBinary(4), "MultiBinary"),
        (gym.spaces.MultiDiscrete([2, 3]), "MultiDiscrete"),
        (gym.spaces.Discrete(5), "Discrete"),
        (gym.spaces.Box(-1, 1, (3, 4)), r"multi-dimensional Box \(shape \(3, 4\)"),
    ],
)
def test_an_unsupported_observation_space_is_named(space, named):
    class Env(gym.Env):
        observation_space, action_space = space, gym.spaces.Discrete(2)

        def reset(self, seed=None, options=None):
            return self.observation_space.sample(), {}

        def step(self, action):
            return self.observation_space.sample(), 0.0, True, False, {}

    with pytest.raises(ValueError, match=f"EquivMlpPolicy needs a flat Box observation space, but this one is {named}"):
        PPO("EquivMlpPolicy", DummyVecEnv([Env]), policy_kwargs={"group": "CartPole-v1"})


def test_hidden_sizes_must_be_integers():
    with pytest.raises(ValueError, match=r"hidden layer sizes must be integers, got 64\.0"):
        PPO("EquivMlpPolicy", "CartPole-v1", policy_kwargs={"net_arch": [64.0]})


def test_symmetry_breaking_wrappers_warn_and_the_metric_sees_through_vecnormalize():
    from stable_baselines3.common.vec_env import VecNormalize

    obs = np.random.default_rng(0).normal(size=(200, 4)).astype(np.float32)
    plain = VecNormalize(DummyVecEnv([lambda: gym.make("CartPole-v1")]), norm_reward=False)
    with pytest.warns(UserWarning, match=r"VecNormalize \(its running mean .* use SymmetricVecNormalize\)"):
        model = PPO("EquivMlpPolicy", plain, n_steps=256, seed=0)
    model.learn(1024)
    assert policy_equivariance_error(model, obs) > 1e-3  # exact to the normalised observations only: it shows
    symmetric = SymmetricVecNormalize(DummyVecEnv([lambda: gym.make("CartPole-v1")]), norm_reward=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = PPO("EquivMlpPolicy", symmetric, n_steps=256, seed=0)
    model.learn(1024)
    assert policy_equivariance_error(model, obs) < 1e-5
    shifted = DummyVecEnv([lambda: gym.wrappers.TransformObservation(gym.make("CartPole-v1"), lambda o: o + 1, None)])
    with pytest.warns(UserWarning, match="TransformObservation"):
        PPO("EquivMlpPolicy", shifted)


@pytest.mark.parametrize("name", list(ALGOS))
def test_model_files_parameters_training_mode_and_predict_forms(name, tmp_path):
    model = make(name)
    model.learn(64 if name in ("PPO", "A2C") else 100)
    obs = observations(model, 32)
    expected = model.predict(obs, deterministic=True)[0]
    model.save(tmp_path / "model.zip")
    loaded = type(model).load(tmp_path / "model.zip")
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], expected)
    # get_parameters / set_parameters move the weights from one model to another, exactly
    other = make(name)
    other.set_parameters(model.get_parameters())
    assert np.array_equal(other.predict(obs, deterministic=True)[0], expected)
    # training mode does not change a deterministic prediction (no dropout, no batch norm)
    model.policy.set_training_mode(True)
    assert np.array_equal(model.predict(obs, deterministic=True)[0], expected)
    model.policy.set_training_mode(False)
    # one observation, a batch, float64, and episode_start
    single = model.predict(obs[0], deterministic=True)[0]
    assert np.allclose(single, expected[0], atol=1e-6)  # a batch of 1 may take another BLAS path
    assert np.allclose(model.predict(obs.astype(np.float64), deterministic=True)[0], expected, atol=1e-5)
    start = np.ones(len(obs), dtype=bool)
    assert np.array_equal(model.predict(obs, episode_start=start, deterministic=True)[0], expected)
    assert policy_equivariance_error(loaded, obs) < 1e-5

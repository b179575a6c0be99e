"""
Symmetric data: ``SymmetricVecNormalize``'s statistics (those of the augmented data, exactly symmetric) against a
plain ``VecNormalize``, its refusal of non-finite observations, and the replay buffer that stores every group image of a
transition.
"""

import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from groups_zoo import zoo
from stable_baselines3 import DQN, PPO, TD3
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_equivariant.buffers import SymmetricReplayBuffer
from sb3_equivariant.groups import get_group
from sb3_equivariant.vec_normalize import NonFiniteObservation, SymmetricRunningMeanStd, SymmetricVecNormalize


@pytest.mark.parametrize("name", ["C2-swap", "C3-cycle", "D4-plane", "C2-signflip"])
def test_running_statistics_are_those_of_the_augmented_data_and_exactly_symmetric(name):
    spec = zoo()[name]
    rng = np.random.default_rng(0)
    rms = SymmetricRunningMeanStd(spec.obs)
    batches = [rng.normal(loc=1.0 + np.arange(spec.obs_dim), scale=2.0, size=(64, spec.obs_dim)) for _ in range(5)]
    for batch in batches:
        rms.update(batch)
    data = np.concatenate(batches)
    augmented = np.concatenate([data @ f.T for f in spec.obs.matrices])
    np.testing.assert_allclose(rms.mean, augmented.mean(0), rtol=1e-6, atol=1e-9)  # count starts at 1e-4
    np.testing.assert_allclose(rms.var, augmented.var(0), rtol=1e-5)
    for f in spec.obs.matrices:
        assert np.array_equal(f @ rms.mean, rms.mean)  # exactly invariant, not just up to round-off
        assert np.array_equal(np.abs(f) @ rms.var, rms.var)
    copied = rms.copy()
    assert isinstance(copied, SymmetricRunningMeanStd) and np.array_equal(copied.var, rms.var)


@pytest.mark.parametrize("name", ["C2-signflip", "D4-plane", "C8-rotation-obs"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_group_images_by_indexing_give_the_statistics_of_the_matrix_products(name, dtype):
    """Signed permutations applied by indexing: the statistics of the products with the matrices, bit for bit."""
    spec = zoo()[name]
    rng = np.random.default_rng(0)
    rms, products = SymmetricRunningMeanStd(spec.obs), SymmetricRunningMeanStd(spec.obs)
    old = SymmetricRunningMeanStd(spec.obs)  # as pickled before the index maps were kept
    del old._signed
    pickled = pickle.loads(pickle.dumps(old))
    assert (rms._signed is None) == (name == "C8-rotation-obs")
    for _ in range(4):
        batch = rng.normal(loc=1.0, scale=2.0, size=(16, spec.obs_dim)).astype(dtype)
        batch[0, 0] = 0.0
        rms.update(batch)
        pickled.update(batch)
        RunningMeanStd.update(products, np.concatenate([batch @ f.T for f in spec.obs.matrices]))
    for other in (products, pickled):
        assert np.array_equal(rms.mean, other.mean) and np.array_equal(rms.var, other.var) and rms.count == other.count


def normalised_policy_error(normalizer, model) -> float:
    """max |pi(norm(F s)) - G pi(norm(s))| on raw states s, for an equivariant policy behind the normalizer."""
    offset = np.array([0.5, 0, 0.05, 0], dtype=np.float32)
    raw = np.random.default_rng(1).normal(scale=[1.0, 1.0, 0.1, 1.0], size=(256, 4)).astype(np.float32) + offset
    spec = model.policy.group_spec
    policy = model.policy
    with th.no_grad():
        probs = policy.get_distribution(th.as_tensor(normalizer.normalize_obs(raw))).distribution.probs
        mirrored = policy.get_distribution(
            th.as_tensor(normalizer.normalize_obs(spec.transform_obs(1, raw)))
        ).distribution.probs
    return (mirrored - probs @ th.tensor(spec.action.matrices[1], dtype=th.float32).T).abs().max().item()


def test_plain_vecnormalize_breaks_equivariance_and_symmetric_one_does_not(tmp_path):
    model = PPO("EquivMlpPolicy", "CartPole-v1", seed=0, policy_kwargs=dict(net_arch=[64]))
    with th.no_grad():  # make the policy confident enough for a statistics mismatch to show
        model.policy.action_net.coefficients.mul_(300)
    errors = {}
    for cls in (VecNormalize, SymmetricVecNormalize):
        venv = cls(make_vec_env("CartPole-v1", n_envs=4, seed=0))
        venv.reset()
        for _ in range(300):  # a biased behaviour policy: always push right
            venv.step(np.ones(4, dtype=int))
        errors[cls.__name__] = normalised_policy_error(venv, model)
    assert errors["VecNormalize"] > 1e-3
    assert errors["SymmetricVecNormalize"] < 1e-6

    path = tmp_path / "vecnormalize.pkl"
    venv.save(path)
    loaded = VecNormalize.load(path, make_vec_env("CartPole-v1", n_envs=4))
    assert isinstance(loaded, SymmetricVecNormalize) and isinstance(loaded.obs_rms, SymmetricRunningMeanStd)
    assert np.array_equal(loaded.obs_rms.mean, venv.obs_rms.mean) and np.array_equal(loaded.obs_rms.var, venv.obs_rms.var)
    loaded.reset()
    loaded.step(np.ones(4, dtype=int))
    assert normalised_policy_error(loaded, model) < 1e-6


def test_symmetric_vecnormalize_errors():
    with pytest.raises(
        ValueError, match="SymmetricVecNormalize needs a symmetry group, and no group is registered for 'MountainCar"
    ):
        SymmetricVecNormalize(make_vec_env("MountainCar-v0", n_envs=1))
    with pytest.raises(ValueError, match="flat Box observations of size 4"):
        SymmetricVecNormalize(make_vec_env("Acrobot-v1", n_envs=1), group="CartPole-v1")
    rotation = zoo()["C8-rotation-obs"]
    from sb3_equivariant.groups import GroupSpec

    c8 = GroupSpec(
        [np.kron(np.eye(2), m) for m in rotation.obs.matrices], [np.eye(2)] * rotation.order, action_type="discrete"
    )
    with pytest.raises(ValueError, match=r"clip_obs=np\.inf"):
        SymmetricVecNormalize(make_vec_env("CartPole-v1", n_envs=1), group=c8)
    SymmetricVecNormalize(make_vec_env("CartPole-v1", n_envs=1), group=c8, clip_obs=np.inf)


def test_replay_buffer_stores_every_image():
    model = TD3("MlpPolicy", "InvertedPendulum-v5", replay_buffer_class=SymmetricReplayBuffer, learning_starts=50, seed=0)
    model.learn(100)
    buffer, spec = model.replay_buffer, get_group("InvertedPendulum-v5")
    assert model.replay_buffer_kwargs == {}  # as given: the algorithm is not written into
    assert buffer.pos == 200  # 100 transitions and their mirror images
    original, image = slice(0, 200, 2), slice(1, 200, 2)
    np.testing.assert_array_equal(buffer.observations[image], spec.transform_obs(1, buffer.observations[original]))
    np.testing.assert_array_equal(buffer.next_observations[image], spec.transform_obs(1, buffer.next_observations[original]))
    np.testing.assert_array_equal(buffer.actions[image], -buffer.actions[original])
    np.testing.assert_array_equal(buffer.rewards[image], buffer.rewards[original])
    np.testing.assert_array_equal(buffer.dones[image], buffer.dones[original])
    # sampled batches hold both the transitions and their images
    batch = buffer.sample(2000)
    first = batch.observations[:, 0].numpy()
    stored = buffer.observations[:200, 0, 0]
    assert np.isin(first, stored[0::2]).any() and np.isin(first, stored[1::2]).any()


def test_replay_buffer_permutes_discrete_actions():
    model = DQN("MlpPolicy", "CartPole-v1", replay_buffer_class=SymmetricReplayBuffer, learning_starts=50, seed=0)
    model.learn(100)
    buffer = model.replay_buffer
    np.testing.assert_array_equal(buffer.actions[1:200:2], 1 - buffer.actions[0:200:2])
    np.testing.assert_array_equal(buffer.observations[1:200:2], -buffer.observations[0:200:2])


def test_replay_buffer_errors():
    with pytest.raises(ValueError, match="optimize_memory_usage"):
        TD3(
            "MlpPolicy",
            "InvertedPendulum-v5",
            replay_buffer_class=SymmetricReplayBuffer,
            optimize_memory_usage=True,
            replay_buffer_kwargs=dict(handle_timeout_termination=False),
        )
    with pytest.raises(ValueError, match="SymmetricReplayBuffer needs a symmetry group"):
        TD3("MlpPolicy", "MountainCarContinuous-v0", replay_buffer_class=SymmetricReplayBuffer)


class NanAfter(gym.ObservationWrapper):
    """Observations turn NaN in their third coordinate from the ``after``-th step on."""

    def __init__(self, env: gym.Env, after: int) -> None:
        super().__init__(env)
        self.after, self.count = after, 0

    def observation(self, observation):
        self.count += 1
        if self.count > self.after:
            observation = observation.copy()
            observation[2] = np.nan
        return observation


def test_symmetric_normaliser_refuses_a_nan_naming_the_step_and_keeps_its_statistics():
    env = SymmetricVecNormalize(DummyVecEnv([lambda: NanAfter(gym.make("CartPole-v1"), after=5)]), group="CartPole-v1")
    env.reset()
    for _ in range(4):
        env.step(np.array([0]))
    mean, var = env.obs_rms.mean.copy(), env.obs_rms.var.copy()
    with pytest.raises(NonFiniteObservation, match=r"vectorised step 5: non-finite observation \(env 0, coordinate 2"):
        env.step(np.array([0]))
    assert np.array_equal(env.obs_rms.mean, mean) and np.array_equal(env.obs_rms.var, var)
    assert np.isfinite(env.obs_rms.mean).all()

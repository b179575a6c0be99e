"""
``EquivMlpPolicy`` for PPO and A2C: exact at initialisation, after learning and after reload; ``net_arch`` and the
options of ``MlpPolicy``; tied standard deviations; the inputs it refuses, with the message that names them.
"""

import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from policy_checks import assert_actor_critic_exact, predictions
from stable_baselines3 import A2C, PPO

from sb3_equivariant import EquivActorCriticPolicy
from sb3_equivariant.groups import GroupSpec

CASES = [(algo, env) for algo in (PPO, A2C) for env in ("CartPole-v1", "InvertedPendulum-v5")]
SMALL = {PPO: dict(n_steps=256, batch_size=64, n_epochs=4), A2C: dict(n_steps=8)}


def sample_obs(env_id: str, n: int = 128, seed: int = 0) -> np.ndarray:
    # states the env visits and wider random ones
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    visited = []
    for _ in range(n):
        obs, _, term, trunc, _ = env.step(env.action_space.sample())
        visited.append(obs)
        if term or trunc:
            obs, _ = env.reset()
    wide = np.random.default_rng(seed).normal(scale=2.0, size=(n, len(obs)))
    return np.concatenate([np.array(visited), wide]).astype(np.float32)


@pytest.mark.parametrize(("algo", "env_id"), CASES, ids=lambda x: getattr(x, "__name__", x))
def test_exact_at_init_after_learning_and_after_reload(algo, env_id, tmp_path):
    model = algo("EquivMlpPolicy", env_id, seed=0, **SMALL[algo])
    assert isinstance(model.policy, EquivActorCriticPolicy)
    obs = sample_obs(env_id)
    assert_actor_critic_exact(model, obs)

    before = predictions(model, obs)
    model.learn(2000)
    after = predictions(model, obs)
    assert not np.array_equal(before["values"], after["values"])  # learning changed the networks
    assert_actor_critic_exact(model, obs)

    path = tmp_path / "model.zip"
    model.save(path)
    np.save(tmp_path / "obs.npy", obs)
    script = textwrap.dedent(
        f"""
        import numpy as np, sys
        sys.path.insert(0, {str(tmp_path.parent)!r})
        import sb3_equivariant  # noqa: F401  (registers the policy class for unpickling)
        from stable_baselines3 import {algo.__name__}
        sys.path.insert(0, {str(__import__("pathlib").Path(__file__).parent)!r})
        from policy_checks import assert_actor_critic_exact, predictions
        model = {algo.__name__}.load({str(path)!r})
        obs = np.load({str(tmp_path / "obs.npy")!r})
        assert_actor_critic_exact(model, obs)
        np.savez({str(tmp_path / "loaded.npz")!r}, **predictions(model, obs))
        """
    )
    subprocess.run([sys.executable, "-c", script], check=True)
    loaded = np.load(tmp_path / "loaded.npz")
    for key, value in after.items():
        assert np.array_equal(loaded[key], value), key


def test_net_arch_dict_and_options():
    model = PPO(
        "EquivMlpPolicy",
        "InvertedPendulum-v5",
        policy_kwargs=dict(net_arch=dict(pi=[32], vf=[16, 16]), activation_fn=th.nn.ReLU, ortho_init=False, log_std_init=-1.0),
    )
    policy = model.policy
    assert policy.mlp_extractor.latent_dim_pi == 32 and policy.mlp_extractor.latent_dim_vf == 16
    assert th.equal(policy.log_std, th.tensor([-1.0]))
    assert_actor_critic_exact(model, sample_obs("InvertedPendulum-v5"))
    # no hidden layers: the heads act on the observation directly
    model = PPO("EquivMlpPolicy", "CartPole-v1", policy_kwargs=dict(net_arch=[]))
    assert_actor_critic_exact(model, sample_obs("CartPole-v1"))


def test_equal_hidden_units_as_mlp_policy():
    equiv = PPO("EquivMlpPolicy", "CartPole-v1", policy_kwargs=dict(net_arch=[64, 64]))
    plain = PPO("MlpPolicy", "CartPole-v1", policy_kwargs=dict(net_arch=[64, 64]))
    assert equiv.policy.mlp_extractor.latent_dim_pi == plain.policy.mlp_extractor.latent_dim_pi == 64
    n_equiv = sum(p.numel() for p in equiv.policy.parameters())
    n_plain = sum(p.numel() for p in plain.policy.parameters())
    assert n_equiv < n_plain  # the constraint removes about half of the free parameters for C2


def test_tied_log_std_for_swapped_action_dims():
    # two action dims swapped by the group share one log_std, a sign-flipped one has its own
    perm = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    spec = GroupSpec([np.eye(4), -np.eye(4)], [np.eye(3), perm], name="toy")
    policy = EquivActorCriticPolicy(
        gym.spaces.Box(-np.inf, np.inf, (4,)), gym.spaces.Box(-1, 1, (3,)), lambda _: 1e-3, group=spec
    )
    assert policy.log_std.shape == (2,)
    assert policy.log_std_index.tolist() == [0, 0, 1]


def test_explicit_group_name_and_spec():
    model = PPO("EquivMlpPolicy", "InvertedPendulum-v4", policy_kwargs=dict(group="InvertedPendulum-v5"))
    assert model.policy.group_spec.name == "InvertedPendulum-v5"
    spec = GroupSpec([np.eye(4), -np.eye(4)], [np.eye(2), np.array([[0.0, 1], [1, 0]])], action_type="discrete")
    model = A2C("EquivMlpPolicy", "CartPole-v1", policy_kwargs=dict(group=spec))
    assert model.policy.group_spec is spec


def test_unknown_env_lists_registered_groups():
    with pytest.raises(
        ValueError, match=r"no group is registered for 'MountainCar-v0'.*CartPole-v1.*policy_kwargs=dict\(group="
    ):
        PPO("EquivMlpPolicy", "MountainCar-v0")


def test_use_sde_rejected():
    with pytest.raises(ValueError, match="use_sde=True"):
        PPO("EquivMlpPolicy", "InvertedPendulum-v5", use_sde=True)


def test_non_box_observations_rejected():
    with pytest.raises(ValueError, match="flat Box observation space"):
        PPO("EquivMlpPolicy", "FrozenLake-v1", policy_kwargs=dict(group="CartPole-v1"))


def test_dimension_mismatch_rejected():
    with pytest.raises(ValueError, match="Discrete actions"):
        PPO("EquivMlpPolicy", "InvertedPendulum-v5", policy_kwargs=dict(group="CartPole-v1"))
    with pytest.raises(ValueError, match="4-dimensional observations"):
        PPO("EquivMlpPolicy", "Acrobot-v1", policy_kwargs=dict(group="CartPole-v1"))


def test_indivisible_net_arch_rejected():
    with pytest.raises(ValueError, match="hidden layer size 63 is not a positive multiple of the group order 2"):
        PPO("EquivMlpPolicy", "CartPole-v1", policy_kwargs=dict(net_arch=[63]))


def test_other_features_extractor_rejected():
    from stable_baselines3.common.torch_layers import NatureCNN

    with pytest.raises(ValueError, match="FlattenExtractor"):
        PPO("EquivMlpPolicy", "CartPole-v1", policy_kwargs=dict(features_extractor_class=NatureCNN))

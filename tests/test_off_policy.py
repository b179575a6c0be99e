"""
``EquivMlpPolicy`` for TD3, DDPG, SAC and TQC: exact at initialisation, after learning and after reload; the options
it takes as ``MlpPolicy`` does and those it refuses.
"""

import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from sb3_contrib import TQC
from stable_baselines3 import DDPG, SAC, TD3

from sb3_equivariant.nn import EquivariantMLP
from sb3_equivariant.policies import EquivSACPolicy, EquivTD3Policy

ALGOS = [TD3, DDPG, SAC, TQC]
SMALL = dict(learning_starts=100, buffer_size=5_000, batch_size=64, policy_kwargs=dict(net_arch=[32, 32]))
ENV = "InvertedPendulum-v5"


def states(n: int = 200, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(scale=1.5, size=(n, 4)).astype(np.float32), rng.uniform(-1, 1, size=(n, 1)).astype(np.float32)


def outputs(policy, obs: np.ndarray, actions: np.ndarray) -> dict[str, th.Tensor]:
    """Everything that must transform with G (actions, means), abs(G) (stds) or stay invariant (Q-values)."""
    obs_t, act_t = th.as_tensor(obs), th.as_tensor(actions)
    with th.no_grad():
        out = {"action": policy.actor(obs_t) if isinstance(policy, EquivTD3Policy) else policy.actor(obs_t, True)}
        if hasattr(policy, "actor_target"):
            out["target_action"] = policy.actor_target(obs_t)
        if hasattr(policy.actor, "get_action_dist_params"):
            mean, log_std, _ = policy.actor.get_action_dist_params(obs_t)
            out["mean"], out["std"] = mean, log_std.exp()
        for name in ("critic", "critic_target"):
            q = getattr(policy, name)(obs_t, act_t)
            out[name] = th.cat([v.flatten(1) for v in q], 1) if isinstance(q, tuple) else q.flatten(1)
    return out


def assert_exact(model) -> None:
    policy, spec = model.policy, model.policy.group_spec
    obs, actions = states()
    ref = outputs(policy, obs, actions)
    for g in range(spec.order):
        got = outputs(policy, spec.transform_obs(g, obs), spec.transform_action(g, actions))
        for key, value in got.items():
            rep = spec.abs_action.matrices[g] if key == "std" else spec.action.matrices[g]
            expected = ref[key] if key.startswith("critic") else ref[key] @ th.tensor(rep, dtype=th.float32).T
            assert (value - expected).abs().max().item() <= 1e-5 * (1 + expected.abs().max().item()), key


def assert_targets_current(model) -> None:
    """Target networks, updated through .data by polyak_update, give what freshly assembled weights give."""
    obs, actions = states()
    x = th.as_tensor(np.concatenate([obs, actions], 1))
    for name in ("actor_target", "critic_target"):
        target = getattr(model.policy, name, None)
        if target is None:
            continue
        for net in target.modules():
            if isinstance(net, EquivariantMLP):
                assert not net.cache_weight
                inp = x if net.in_features == 5 else x[:, :4]
                with th.no_grad():
                    fresh = inp
                    for i, (w, b) in enumerate(net.assemble_dense()):
                        fresh = th.nn.functional.linear(fresh, w, b)
                        fresh = net.activation(fresh) if i < net.n_activations else fresh
                    assert th.allclose(net(inp), fresh, rtol=0, atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ALGOS, ids=lambda a: a.__name__)
def test_exact_at_init_after_learning_and_after_reload(algo, tmp_path):
    model = algo("EquivMlpPolicy", ENV, seed=0, **SMALL)
    assert_exact(model)
    before = outputs(model.policy, *states())
    model.learn(1_000)
    after = outputs(model.policy, *states())
    for key in after:
        assert not th.equal(before[key], after[key]), key  # learning (and polyak updates) changed every network
    assert_exact(model)
    assert_targets_current(model)

    path = tmp_path / "model.zip"
    model.save(path)
    obs, actions = states()
    np.savez(tmp_path / "inputs.npz", obs=obs, actions=actions)
    script = textwrap.dedent(
        f"""
        import sys
        import numpy as np
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        import sb3_equivariant  # noqa: F401
        from {algo.__module__.split(".")[0]} import {algo.__name__}
        from test_off_policy import assert_exact, outputs
        model = {algo.__name__}.load({str(path)!r})
        assert_exact(model)
        data = np.load({str(tmp_path / "inputs.npz")!r})
        result = outputs(model.policy, data["obs"], data["actions"])
        np.savez({str(tmp_path / "loaded.npz")!r}, **{{k: v.numpy() for k, v in result.items()}})
        """
    )
    subprocess.run([sys.executable, "-c", script], check=True)
    loaded = np.load(tmp_path / "loaded.npz")
    for key, value in after.items():
        assert np.array_equal(loaded[key], value.numpy()), key
    assert np.array_equal(model.predict(obs, deterministic=True)[0], algo.load(path).predict(obs, deterministic=True)[0])


def test_policy_kwargs_like_mlp_policy():
    model = TQC("EquivMlpPolicy", ENV, policy_kwargs=dict(net_arch=dict(pi=[16], qf=[32, 32]), n_quantiles=5, n_critics=3))
    assert len(model.critic.q_networks) == 3
    assert model.critic.q_networks[0].out_features == 5
    assert model.actor.net.layers[0].out_channels * 2 == 16
    model = TD3(
        "EquivMlpPolicy", ENV, policy_kwargs=dict(net_arch=[8], activation_fn=th.nn.Tanh, share_features_extractor=True)
    )
    assert isinstance(model.actor.mu[0].activation, th.nn.Tanh)
    assert_exact(model)


def test_use_sde_rejected():
    for algo in (SAC, TQC):
        with pytest.raises(ValueError, match="use_sde=True"):
            algo("EquivMlpPolicy", ENV, use_sde=True)


def test_asymmetric_action_bounds_rejected():
    with pytest.raises(ValueError, match="does not map the action bounds"):
        EquivSACPolicy(
            gym.spaces.Box(-np.inf, np.inf, (4,)), gym.spaces.Box(0.0, 1.0, (1,)), lambda _: 1e-3, group="InvertedPendulum-v5"
        )


def test_discrete_group_rejected_for_box_actions():
    with pytest.raises(ValueError, match="built for Discrete actions"):
        TD3("EquivMlpPolicy", ENV, policy_kwargs=dict(group="CartPole-v1"))


def test_unknown_env_rejected():
    with pytest.raises(ValueError, match="no group is registered"):
        SAC("EquivMlpPolicy", "MountainCarContinuous-v0")

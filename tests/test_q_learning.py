"""The Q-learning EquivMlpPolicy (DQN, QR-DQN): Q(F s) = P Q(s) for every weight SB3 can give it."""

import numpy as np
import pytest
import torch as th
from sb3_contrib import QRDQN
from stable_baselines3 import DQN

import sb3_equivariant  # noqa: F401  (registers the policy names)
from sb3_equivariant.export import export_actor
from sb3_equivariant.groups import get_group
from sb3_equivariant.nn import set_weight_cache

# tau < 1 and a target update every step, so that polyak_update's .data writes take part
SMALL = {"learning_starts": 50, "tau": 0.5, "target_update_interval": 1, "train_freq": 1, "seed": 0}
CASES = {
    "DQN-CartPole": (DQN, "CartPole-v1", {}),
    "DQN-LunarLander": (DQN, "LunarLander-v3", {}),
    "QRDQN-Acrobot": (QRDQN, "Acrobot-v1", {"n_quantiles": 7}),
}


def make(case: str, **extra):
    algo, env_id, policy_kwargs = CASES[case]
    return algo("EquivMlpPolicy", env_id, policy_kwargs={"net_arch": [16, 16], **policy_kwargs}, **{**SMALL, **extra})


def networks(model) -> dict[str, th.nn.Module]:
    policy = model.policy
    if isinstance(model, QRDQN):
        return {"online": policy.quantile_net, "target": policy.quantile_net_target}
    return {"online": policy.q_net, "target": policy.q_net_target}


def states(model, n: int = 64) -> th.Tensor:
    dim = model.observation_space.shape[0]
    return th.as_tensor(np.random.default_rng(1).normal(size=(n, dim)) * 2, dtype=th.float32)


def assert_exact(model) -> None:
    """Every Q-value (every quantile) of the online and target networks permuted with the actions."""
    group = model.policy.group_spec
    obs = states(model)
    for name, net in networks(model).items():
        with th.no_grad():
            q = net(obs)
            for g in range(group.order):
                obs_g = obs @ th.tensor(np.array(group.obs.matrices[g]), dtype=th.float32).T
                expected = q @ th.as_tensor(group.action.matrices[g], dtype=th.float32).T
                error = (net(obs_g) - expected).abs().max().item()
                assert error < 1e-5 * (1 + q.abs().max().item()), (name, g, error)


@pytest.mark.parametrize("case", list(CASES))
def test_exact_at_random_weights_after_learning_and_after_reload(case, tmp_path):
    model = make(case)
    assert_exact(model)
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    model.learn(400)
    changed = [k for k, v in model.policy.state_dict().items() if not th.equal(v, before[k])]
    assert any(k.startswith(("q_net_target", "quantile_net_target")) for k in changed)  # polyak updates took place
    assert_exact(model)
    target, obs = networks(model)["target"], states(model)
    with th.no_grad():  # polyak_update wrote the target through .data after its last call: the cache must see it
        cached = target(obs)
        set_weight_cache(target, False)
        assembled = target(obs)
        set_weight_cache(target, True)
    assert th.equal(cached, assembled)
    model.save(tmp_path / "model.zip")
    loaded = type(model).load(tmp_path / "model.zip")
    assert loaded.policy.group_spec.to_record() == model.policy.group_spec.to_record()
    obs = states(model)
    for name, net in networks(loaded).items():
        with th.no_grad():
            assert th.equal(net(obs), networks(model)[name](obs)), name
    assert_exact(loaded)


@pytest.mark.parametrize("case", ["DQN-CartPole", "QRDQN-Acrobot"])
def test_exact_after_every_weight_write(case):
    model, other = make(case), make(case, seed=5)
    obs = states(model)
    model.predict(obs.numpy(), deterministic=True)  # fills any weight cache
    model.set_parameters(other.get_parameters())
    with th.no_grad():
        assert th.equal(networks(model)["online"](obs), networks(other)["online"](obs))
    vector = model.policy.parameters_to_vector()
    model.policy.load_from_vector(vector + np.random.default_rng(2).normal(size=vector.shape).astype(np.float32))
    with th.no_grad():
        rebuilt = type(model.policy)(**model.policy._get_constructor_parameters())
        rebuilt.load_state_dict(model.policy.state_dict())
        net, fresh = networks(model)["online"], (rebuilt.quantile_net if isinstance(model, QRDQN) else rebuilt.q_net)
        assert th.equal(net(obs), fresh(obs))  # the new weights, not the cached ones
    assert_exact(model)


@pytest.mark.parametrize("case", list(CASES))
def test_the_greedy_action_of_a_mirrored_state_is_the_mirrored_action(case):
    model = make(case)
    model.learn(200)
    group = get_group(CASES[case][1])
    obs = states(model).numpy()
    actions = model.predict(obs, deterministic=True)[0]
    for g in range(group.order):
        mirrored = model.predict((obs @ group.obs.matrices[g].T).astype(np.float32), deterministic=True)[0]
        np.testing.assert_array_equal(mirrored, group.transform_action(g, actions))


def test_a_tie_at_a_fixed_state_is_broken_towards_the_first_action():
    model = make("DQN-CartPole")
    fixed = np.zeros((1, 4), dtype=np.float32)  # the mirror fixes the upright cart at rest
    with th.no_grad():
        q = model.policy.q_net(th.as_tensor(fixed))
    assert q[0, 0].item() == pytest.approx(q[0, 1].item(), abs=1e-6)  # both pushes are worth the same there
    assert model.predict(fixed, deterministic=True)[0][0] == 0  # argmax takes the first, for the mirrored agent too


def test_a_group_for_box_actions_is_refused():
    with pytest.raises(ValueError, match="built for flat Box actions, but the action space is Discrete"):
        DQN("EquivMlpPolicy", "CartPole-v1", policy_kwargs={"group": "InvertedPendulum-v5"})


def test_a_rotation_group_is_refused():
    with pytest.raises(ValueError, match="rotation"):
        DQN("EquivMlpPolicy", "CartPole-v1", policy_kwargs={"group": "Reacher-v5/SO2"})


@pytest.mark.parametrize("case", ["DQN-CartPole", "QRDQN-Acrobot"])
def test_the_metrics_and_the_callback_measure_the_q_values_permuted_with_the_actions(case, tmp_path):
    from sb3_equivariant.callbacks import EquivarianceCallback
    from sb3_equivariant.errors import UserError
    from sb3_equivariant.metrics import policy_equivariance_error, q_invariance_error

    model, (algo, env_id, policy_kwargs) = make(case), CASES[case]
    plain = algo("MlpPolicy", env_id, policy_kwargs={"net_arch": [16, 16], **policy_kwargs}, **SMALL)
    obs = states(model).numpy()
    assert policy_equivariance_error(model, obs) < 1e-6
    assert policy_equivariance_error(plain, obs) > 1e-3  # a plain Q-network is far from it
    with pytest.raises(UserError, match="no Q-values to measure; the metrics measure its Q-values of every action"):
        q_invariance_error(model, obs, np.zeros(len(obs)))
    callback = EquivarianceCallback(eval_freq=100, log_path=tmp_path / "equivariance.csv")
    model.learn(300, callback=callback)
    assert callback.history and all(row["policy"] < 1e-5 for row in callback.history)
    assert set(callback.history[-1]) == {"timestep", "policy"}
    assert (tmp_path / "equivariance.csv").read_text().splitlines()[0] == "timestep,policy"


@pytest.mark.parametrize("case", ["DQN-LunarLander", "QRDQN-Acrobot"])
def test_the_greedy_policy_exports_and_stays_equivariant(case, tmp_path):
    model = make(case)
    model.learn(200)
    errors = export_actor(model, tmp_path / "greedy.onnx", "onnx")
    assert errors == {"predict_error": 0.0, "equivariance_error": 0.0}

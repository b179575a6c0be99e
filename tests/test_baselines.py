"""The soft-symmetry baselines: mirror data augmentation for PPO/A2C and the mirror loss for PPO/A2C/SAC."""

from functools import partial

import numpy as np
import pytest
import torch as th
from cartpole_runs import assert_plays_cartpole, learn_cartpole
from gymnasium import spaces
from stable_baselines3 import A2C, PPO, SAC, TD3
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.sac.policies import Actor

import sb3_equivariant  # noqa: F401
from sb3_equivariant.buffers import SymmetricRolloutBuffer
from sb3_equivariant.groups import get_group
from sb3_equivariant.metrics import policy_equivariance_error
from sb3_equivariant.nn.mirror import mirror_loss, with_loss_gradient
from sb3_equivariant.policies import MirrorLossActorCriticPolicy, MirrorLossSACPolicy
from sb3_equivariant.policies.mirror_loss import MirrorLossSACActor, policy_mirror_loss

pytestmark = pytest.mark.slow

ENVS = ["CartPole-v1", "InvertedPendulum-v5"]


def random_obs(n: int = 256, seed: int = 0) -> th.Tensor:
    return th.as_tensor(np.random.default_rng(seed).normal(scale=0.5, size=(n, 4)).astype(np.float32))


def rows(*columns: np.ndarray) -> np.ndarray:
    """The columns side by side, rows sorted: a minibatch compared as a multiset of samples."""
    table = np.concatenate([np.asarray(c, dtype=np.float64).reshape(len(c), -1) for c in columns], axis=1)
    return table[np.lexsort(table.T[::-1])]


# ----------------------------------------------------------------- SymmetricRolloutBuffer
@pytest.mark.parametrize("env_id", ENVS)
def test_rollout_buffer_minibatches_hold_their_mirror_images(env_id):
    th.set_num_threads(1)
    n_envs, n_steps, batch_size = 4, 32, 32
    env = make_vec_env(env_id, n_envs=n_envs, seed=0)
    model = PPO(
        "MlpPolicy", env, n_steps=n_steps, batch_size=batch_size, n_epochs=1, rollout_buffer_class=SymmetricRolloutBuffer
    )
    model.learn(n_steps * n_envs)  # one real rollout, and one epoch of training on the augmented minibatches
    buffer, spec = model.rollout_buffer, get_group(env_id)
    assert model.rollout_buffer_kwargs == {}  # as given: the algorithm is not written into
    stored = buffer.observations, buffer.actions, buffer.values, buffer.log_probs, buffer.advantages, buffer.returns
    firsts = []
    batches = list(buffer.get(batch_size))
    assert len(batches) == n_steps * n_envs // batch_size  # as many minibatches as without augmentation
    for batch in batches:
        obs, actions = batch.observations.numpy(), batch.actions.numpy()
        repeated = [t.numpy() for t in (batch.old_values, batch.old_log_prob, batch.advantages, batch.returns)]
        assert len(obs) == len(actions) == spec.order * batch_size and all(len(t) == len(obs) for t in repeated)
        first = slice(0, batch_size)
        for g in range(1, spec.order):
            block = slice(g * batch_size, (g + 1) * batch_size)
            np.testing.assert_allclose(obs[block], spec.transform_obs(g, obs[first]), rtol=0, atol=1e-7)
            if spec.action_type == "discrete":
                expected = spec.transform_action(g, actions[first].astype(np.int64)).astype(np.float32)
                np.testing.assert_array_equal(actions[block], expected)
                assert not np.array_equal(actions[block], actions[first])
            else:
                np.testing.assert_array_equal(actions[block], spec.transform_action(g, actions[first]))
            for t in repeated:
                np.testing.assert_array_equal(t[block], t[first])
        firsts.append((obs[first], actions[first], *(t[first] for t in repeated)))
    # the first blocks are the stored rollout, each sample once
    np.testing.assert_array_equal(rows(*(np.concatenate(c) for c in zip(*firsts))), rows(*stored))


def test_a2c_whole_buffer_is_augmented():
    th.set_num_threads(1)
    model = A2C(
        "MlpPolicy", make_vec_env("CartPole-v1", n_envs=4, seed=0), n_steps=8, rollout_buffer_class=SymmetricRolloutBuffer
    )
    model.learn(32)
    (batch,) = model.rollout_buffer.get(None)
    assert len(batch.observations) == len(batch.actions) == len(batch.advantages) == 2 * 32
    np.testing.assert_array_equal(batch.observations[32:], -batch.observations[:32])
    np.testing.assert_array_equal(batch.actions[32:], 1 - batch.actions[:32])
    np.testing.assert_array_equal(batch.advantages[32:], batch.advantages[:32])
    np.testing.assert_array_equal(batch.old_log_prob[32:], batch.old_log_prob[:32])


def test_rollout_buffer_errors():
    with pytest.raises(ValueError, match=r"group 'Acrobot-v1' acts on 6-dimensional observations.*shape \(4,\)"):
        PPO(
            "MlpPolicy",
            "CartPole-v1",
            rollout_buffer_class=SymmetricRolloutBuffer,
            rollout_buffer_kwargs=dict(group="Acrobot-v1"),
        )
    with pytest.raises(ValueError, match="built for flat Box actions, but the action space is Discrete"):
        SymmetricRolloutBuffer(8, spaces.Box(-1, 1, (4,)), spaces.Discrete(2), group="InvertedPendulum-v5")
    with pytest.raises(ValueError, match="does not support Dict observation spaces"):
        SymmetricRolloutBuffer(8, spaces.Dict(x=spaces.Box(-1, 1, (4,))), spaces.Discrete(2), group="CartPole-v1")
    with pytest.raises(ValueError, match="SymmetricRolloutBuffer needs a symmetry group, and no group is registered"):
        PPO("MlpPolicy", "MountainCar-v0", rollout_buffer_class=SymmetricRolloutBuffer)


# ----------------------------------------------------------------- the mirror loss and its gradient
def test_mirror_loss_function_and_gradient_carrier():
    outputs, mirrored = th.randn(5, 3, requires_grad=True), th.randn(2, 5, 3, requires_grad=True)
    matrices = th.stack([th.eye(3)[[1, 0, 2]], -th.eye(3)])
    expected = th.stack([((mirrored[k] - outputs @ matrices[k].T) ** 2).mean() for k in range(2)]).mean()
    th.testing.assert_close(mirror_loss(outputs, mirrored, matrices), expected)
    assert mirror_loss(outputs, mirrored[:0], matrices[:0]).item() == 0
    with pytest.raises(ValueError, match="one matrix per group element"):
        mirror_loss(outputs, mirrored, matrices[:1])
    # the carrier keeps its value; backward passes its gradient through and gives the loss exactly 1
    carrier, loss = th.randn(4, requires_grad=True), th.tensor(2.0, requires_grad=True)
    out = with_loss_gradient(carrier, loss)
    assert th.equal(out, carrier)
    upstream = th.randn(4)
    out.backward(upstream)
    assert th.equal(carrier.grad, upstream) and loss.grad.item() == 1.0
    carrier.grad, loss.grad = None, None
    th.clamp(with_loss_gradient(carrier, loss), max=-1e9).sum().backward()  # no gradient reaches the carrier
    assert carrier.grad.abs().max().item() == 0 and loss.grad.item() == 1.0
    with pytest.raises(ValueError, match="must be a scalar"):
        with_loss_gradient(carrier, th.ones(2))


@pytest.mark.parametrize(
    "algo, env_id", [(PPO, "CartPole-v1"), (PPO, "InvertedPendulum-v5"), (A2C, "CartPole-v1"), (SAC, "InvertedPendulum-v5")]
)
def test_mirror_loss_is_zero_for_equivariant_policies_and_positive_for_plain_ones(algo, env_id):
    kwargs = {} if algo is SAC else dict(ortho_init=False)  # SB3's orthogonal init zeroes biases: an odd tanh MLP
    spec, obs = get_group(env_id), random_obs()
    with th.no_grad():
        plain = policy_mirror_loss(algo("MlpPolicy", env_id, policy_kwargs=kwargs, seed=0).policy, obs, spec).item()
        equivariant = policy_mirror_loss(algo("EquivMlpPolicy", env_id, policy_kwargs=kwargs, seed=0).policy, obs, spec).item()
    assert equivariant < 1e-10
    assert plain > 1e-4


def gradients(module: th.nn.Module) -> list[th.Tensor]:
    return [th.zeros_like(p) if p.grad is None else p.grad.clone() for p in module.parameters()]


def evaluate(policy, obs: th.Tensor, actions: th.Tensor, carrying: bool) -> tuple[th.Tensor, th.Tensor]:
    """(values or actions, log-probabilities) of a training pass, with or without the mirror-loss gradient."""
    th.manual_seed(0)  # SAC samples its actions: the same noise in both passes
    if isinstance(policy, ActorCriticPolicy):
        values, log_prob, _ = (policy.evaluate_actions if carrying else partial(ActorCriticPolicy.evaluate_actions, policy))(
            obs, actions
        )
        return values, log_prob
    actor = policy.actor
    return actor.action_log_prob(obs) if carrying else Actor.action_log_prob(actor, obs)


@pytest.mark.parametrize("algo, env_id", [(PPO, "CartPole-v1"), (PPO, "InvertedPendulum-v5"), (SAC, "InvertedPendulum-v5")])
def test_injected_gradient_is_the_gradient_of_the_weighted_mirror_loss(algo, env_id):
    weight = 2.5
    kwargs = dict(mirror_loss_weight=weight) if algo is SAC else dict(mirror_loss_weight=weight, ortho_init=False)
    model = algo("MirrorLossMlpPolicy", env_id, policy_kwargs=kwargs, seed=0)
    policy, spec = model.policy, get_group(env_id)
    trained = policy if algo is not SAC else policy.actor
    obs = random_obs(64)
    actions = th.as_tensor(np.stack([model.action_space.sample() for _ in range(64)])).float()
    if algo is PPO and spec.action_type == "discrete":
        actions = actions.long().flatten()

    loss = weight * policy_mirror_loss(policy, obs, spec)
    expected = [
        th.zeros_like(p) if g is None else g
        for p, g in zip(trained.parameters(), th.autograd.grad(loss, list(trained.parameters()), allow_unused=True))
    ]
    assert max(g.abs().max().item() for g in expected) > 1e-6

    # no gradient from downstream: what reaches the parameters is exactly the mirror loss's gradient
    trained.zero_grad()
    first, log_prob = evaluate(policy, obs, actions, carrying=True)
    assert policy.last_mirror_loss == pytest.approx(loss.item() / weight, rel=1e-6)
    log_prob.backward(th.zeros_like(log_prob))
    for got, want in zip(gradients(trained), expected):
        th.testing.assert_close(got, want, rtol=1e-5, atol=1e-8)

    # an algorithm's loss (here with a clamped term, as PPO's clipping): its gradient plus the mirror loss's
    def algorithm_loss(first: th.Tensor, log_prob: th.Tensor) -> th.Tensor:
        return (log_prob * th.linspace(-1, 1, len(log_prob))).mean() + th.clamp(first, -1e-3, 1e-3).pow(2).mean()

    trained.zero_grad()
    first_plain, log_prob_plain = evaluate(policy, obs, actions, carrying=False)
    assert th.equal(log_prob_plain, log_prob) and th.equal(first_plain, first)  # the carrier keeps its values
    algorithm_loss(first_plain, log_prob_plain).backward()
    plain_gradients = gradients(trained)
    trained.zero_grad()
    algorithm_loss(*evaluate(policy, obs, actions, carrying=True)).backward()
    for got, plain, want in zip(gradients(trained), plain_gradients, expected):
        th.testing.assert_close(got - plain, want, rtol=1e-4, atol=1e-7)

    # without gradients (rollouts, SAC's next-state actions) the mirror loss is not computed
    (policy.actor if algo is SAC else policy).last_mirror_loss = -1.0
    with th.no_grad():
        evaluate(policy, obs, actions, carrying=True)
    assert policy.last_mirror_loss == -1.0


# ----------------------------------------------------------------- learning
def test_ppo_with_symmetric_rollout_buffer_learns_cartpole():
    model, evaluation = learn_cartpole(policy="MlpPolicy", rollout_buffer_class=SymmetricRolloutBuffer)
    assert_plays_cartpole(model, evaluation, min_return=150)


def test_ppo_with_mirror_loss_learns_cartpole():
    model, evaluation = learn_cartpole(policy="MirrorLossMlpPolicy")
    assert isinstance(model.policy, MirrorLossActorCriticPolicy) and np.isfinite(model.policy.last_mirror_loss)
    assert_plays_cartpole(model, evaluation, min_return=150)


def test_sac_with_mirror_loss_becomes_more_symmetric_than_plain_sac():
    th.set_num_threads(1)
    spec, obs = get_group("InvertedPendulum-v5"), random_obs()
    results = {}
    for policy in ("MirrorLossMlpPolicy", "MlpPolicy"):
        model = SAC(policy, "InvertedPendulum-v5", learning_starts=100, policy_kwargs=dict(net_arch=[64, 64]), seed=0)
        with th.no_grad():
            before = policy_mirror_loss(model.policy, obs, spec).item()
        model.learn(400)
        visited = model.replay_buffer.observations[: model.replay_buffer.pos, 0]
        with th.no_grad():
            after = policy_mirror_loss(model.policy, obs, spec).item()
        results[policy] = before, after, policy_equivariance_error(model, visited, spec)
    (before, mirror_after, mirror_error), (plain_before, plain_after, plain_error) = results.values()
    assert before == plain_before  # same seed, same initial actor
    assert mirror_after < 0.5 * before  # the mirror loss of the actor falls (to 0.01x with seed 0; 0.004-0.35x over seeds 0-3)
    assert mirror_after < 0.2 * plain_after  # ... far below plain SAC's after the same training (0.04-0.12x over seeds 0-3)
    assert mirror_error < 0.75 * plain_error  # and so does the equivariance error (mean and std) on visited states (0.1-0.5x)


# ----------------------------------------------------------------- registration, save/load, bad input
def test_aliases():
    assert PPO.policy_aliases["MirrorLossMlpPolicy"] is MirrorLossActorCriticPolicy
    assert A2C.policy_aliases["MirrorLossMlpPolicy"] is MirrorLossActorCriticPolicy
    assert SAC.policy_aliases["MirrorLossMlpPolicy"] is MirrorLossSACPolicy
    assert "MirrorLossMlpPolicy" not in TD3.policy_aliases


def test_mirror_loss_networks_are_mlp_policy_networks():
    for algo, env_id in ((PPO, "InvertedPendulum-v5"), (SAC, "InvertedPendulum-v5")):
        plain = algo("MlpPolicy", env_id, seed=0).policy.state_dict()
        mirror = algo("MirrorLossMlpPolicy", env_id, seed=0).policy.state_dict()
        assert mirror.keys() == plain.keys()  # the group is kept outside the state dict
        assert all(plain[k].shape == mirror[k].shape for k in plain)


@pytest.mark.parametrize("algo, env_id", [(PPO, "CartPole-v1"), (SAC, "InvertedPendulum-v5")])
def test_mirror_loss_model_save_load_round_trip(algo, env_id, tmp_path):
    th.set_num_threads(1)
    kwargs = dict(rollout_buffer_class=SymmetricRolloutBuffer, n_steps=64, batch_size=32) if algo is PPO else {}
    model = algo("MirrorLossMlpPolicy", env_id, policy_kwargs=dict(mirror_loss_weight=2.5), seed=0, **kwargs)
    model.learn(128 if algo is PPO else 10)
    model.save(tmp_path / "model")
    loaded = algo.load(tmp_path / "model")
    spec = get_group(env_id)
    model.policy.save(tmp_path / "policy.pt")
    for policy in (loaded.policy, type(model.policy).load(tmp_path / "policy.pt")):
        assert type(policy) is type(model.policy)
        assert policy.mirror_loss_weight == 2.5 and policy.group_spec.same_matrices(spec)
        assert policy.group_spec.name == env_id
        if algo is SAC:
            assert isinstance(policy.actor, MirrorLossSACActor) and policy.actor.mirror_loss_weight == 2.5
    obs = random_obs(16).numpy()
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    if algo is PPO:  # loaded with its env, the augmentation has the env's group at once
        with_env = algo.load(tmp_path / "model", env=make_vec_env(env_id, n_envs=1))
        assert isinstance(with_env.rollout_buffer, SymmetricRolloutBuffer)
        assert with_env.rollout_buffer.group_spec.same_matrices(spec)


@pytest.mark.parametrize("weight", [-1.0, float("nan"), float("inf"), "4", True])
@pytest.mark.parametrize("algo, env_id", [(PPO, "CartPole-v1"), (SAC, "InvertedPendulum-v5")])
def test_bad_mirror_loss_weight_is_rejected(algo, env_id, weight):
    with pytest.raises(ValueError, match="mirror_loss_weight must be a finite number >= 0"):
        algo("MirrorLossMlpPolicy", env_id, policy_kwargs=dict(mirror_loss_weight=weight))


def test_mirror_loss_policy_needs_a_matching_group():
    with pytest.raises(ValueError, match="MirrorLossMlpPolicy needs a symmetry group, and no group is registered"):
        PPO("MirrorLossMlpPolicy", "MountainCar-v0")
    with pytest.raises(ValueError, match="acts on 6-dimensional observations"):
        PPO("MirrorLossMlpPolicy", "CartPole-v1", policy_kwargs=dict(group="Acrobot-v1"))
    model = PPO("MirrorLossMlpPolicy", "CartPole-v1", policy_kwargs=dict(mirror_loss_weight=0))
    model.learn(64)  # weight 0: plain PPO, the loss is never computed
    assert np.isnan(model.policy.last_mirror_loss)


def test_an_augmented_model_loaded_without_an_env_finds_its_group_when_it_trains(tmp_path):
    model = PPO("MlpPolicy", "CartPole-v1", n_steps=64, batch_size=32, rollout_buffer_class=SymmetricRolloutBuffer)
    model.save(tmp_path / "model")
    loaded = PPO.load(tmp_path / "model")  # no env: the buffer cannot know its group yet
    loaded.set_env(make_vec_env("CartPole-v1", n_envs=1))
    loaded.learn(64)
    assert loaded.rollout_buffer.group_spec.same_matrices(get_group("CartPole-v1"))

"""RecurrentPPO's EquivMlpLstmPolicy: a mirrored observation sequence gives the mirrored states and actions, every step."""

import numpy as np
import pytest
import rl_zoo3.import_envs  # noqa: F401  (registers the NoVel envs)
import torch as th
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from stable_baselines3.common.env_util import make_vec_env

import sb3_equivariant  # noqa: F401  (registers the policy names)
from sb3_equivariant.export import export_actor
from sb3_equivariant.groups import GroupSpec, check_symmetry, find_group
from sb3_equivariant.nn import EquivariantLSTM
from sb3_equivariant.recurrent_buffer import install_rollout_buffer

LSTM_OPTIONS = {
    "critic-lstm": {"enable_critic_lstm": True},
    "shared-lstm": {"shared_lstm": True, "enable_critic_lstm": False},
    "linear-critic": {"enable_critic_lstm": False},
}
#: Each way of giving the critic its features, with Discrete and Box actions, permuted and signed
CASES = [("CartPoleNoVel-v1", "critic-lstm"), ("PendulumNoVel-v1", "shared-lstm"), ("LunarLanderNoVel-v3", "linear-critic"),
         ("LunarLanderContinuousNoVel-v3", "critic-lstm")]  # fmt: skip
STEPS, N_SEQ = 200, 3


def make(env_id: str, n_lstm_layers: int = 1, **options) -> RecurrentPPO:
    kwargs = {"lstm_hidden_size": 16, "n_lstm_layers": n_lstm_layers, "net_arch": {"pi": [8], "vf": [8]}, **options}
    return RecurrentPPO("EquivMlpLstmPolicy", env_id, n_steps=32, batch_size=32, n_epochs=2, policy_kwargs=kwargs, seed=0)


def matrices(policy, g: int) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """The observation, action and hidden-state matrices of element g."""
    group = policy.group_spec
    hidden = group.obs.regular().matrices[g]
    channels = policy.lstm_output_dim // len(hidden)
    return tuple(
        th.tensor(np.array(m), dtype=th.float32)
        for m in (group.obs.matrices[g], group.action.matrices[g], np.kron(np.eye(channels), hidden))
    )


def sequence(policy, seed: int = 0) -> tuple[th.Tensor, th.Tensor]:
    """Observations (STEPS, N_SEQ, dim) and episode starts (STEPS, N_SEQ), with starts inside every sequence."""
    rng = np.random.default_rng(seed)
    obs = th.as_tensor(rng.normal(size=(STEPS, N_SEQ, policy.observation_space.shape[0])), dtype=th.float32)
    starts = th.as_tensor(rng.random((STEPS, N_SEQ)) < 0.05, dtype=th.float32)
    starts[0] = 1.0
    return obs, starts


def zero_states(policy) -> tuple[th.Tensor, th.Tensor]:
    shape = (policy.lstm_actor.num_layers, N_SEQ, policy.lstm_output_dim)
    return th.zeros(shape), th.zeros(shape)


def outputs(dist) -> th.Tensor:
    """What an action distribution is: the logits, or the Gaussian's mean and standard deviation side by side."""
    inner = dist.distribution
    return inner.logits if isinstance(inner, th.distributions.Categorical) else th.cat([inner.mean, inner.stddev], -1)


def assert_exact_step_by_step(policy) -> None:
    """Acting as in a rollout, one step at a time: mirrored distributions, values and states at every step."""
    obs, starts = sequence(policy)
    for g in range(1, policy.group_spec.order):
        f, a, p = matrices(policy, g)
        states, mirrored = zero_states(policy), zero_states(policy)
        with th.no_grad():
            for t in range(STEPS):
                # SB3's distribution objects are reused from call to call: read each before the next
                dist, states_next = policy.get_distribution(obs[t], states, starts[t])
                expected = outputs(dist)
                dist_g, mirrored = policy.get_distribution(obs[t] @ f.T, mirrored, starts[t])
                if expected.shape[-1] == a.shape[0]:
                    expected = expected @ a.T
                else:  # Gaussian: the mean is permuted (and signed), the standard deviation only permuted
                    expected = th.cat([expected[:, : a.shape[0]] @ a.T, expected[:, a.shape[0] :] @ a.abs().T], -1)
                assert (outputs(dist_g) - expected).abs().max() < 1e-5, (g, t)
                for state, state_g in zip(states_next, mirrored):
                    assert (state_g - state @ p.T).abs().max() < 1e-5, (g, t)
                values = policy.predict_values(obs[t], states, starts[t])
                values_g = policy.predict_values(obs[t] @ f.T, (states[0] @ p.T, states[1] @ p.T), starts[t])
                assert (values_g - values).abs().max() < 1e-5, (g, t)
                states = states_next


def assert_exact_on_sequences(policy) -> None:
    """Training's path: whole sequences with episode starts inside (``evaluate_actions``), mirrored actions alike."""
    obs, starts = sequence(policy, seed=1)
    flat_obs = obs.transpose(0, 1).reshape(N_SEQ * STEPS, -1)  # sequence-major, as the recurrent buffer batches them
    flat_starts = starts.transpose(0, 1).reshape(-1)
    with th.no_grad():
        actions = th.as_tensor(np.stack([policy.action_space.sample() for _ in range(N_SEQ * STEPS)]))
    for g in range(1, policy.group_spec.order):
        f, a, _ = matrices(policy, g)
        if actions.ndim == 1:  # Discrete: action i's image is the one its one-hot vector is sent to
            mirrored_actions = a.argmax(0)[actions]
        else:
            mirrored_actions = actions.float() @ a.T
        states = RNNStates(zero_states(policy), zero_states(policy))
        with th.no_grad():
            values, log_prob, entropy = policy.evaluate_actions(flat_obs, actions, states, flat_starts)
            values_g, log_prob_g, entropy_g = policy.evaluate_actions(flat_obs @ f.T, mirrored_actions, states, flat_starts)
        for x, y in ((values, values_g), (log_prob, log_prob_g), (entropy, entropy_g)):
            assert (x - y).abs().max() < 1e-4 * (1 + x.abs().max()), g


@pytest.mark.parametrize(("env_id", "options"), CASES)
def test_a_mirrored_sequence_gives_mirrored_actions_and_the_same_values_at_random_weights(env_id, options):
    model = make(env_id, **LSTM_OPTIONS[options])
    assert_exact_step_by_step(model.policy)
    assert_exact_on_sequences(model.policy)


def test_exact_with_two_layers_after_training_and_after_reload(tmp_path):
    model = make("PendulumNoVel-v1", n_lstm_layers=2)
    before = model.policy.lstm_actor.coefficients.detach().clone()
    model.learn(64)
    assert not th.equal(before, model.policy.lstm_actor.coefficients)
    assert_exact_step_by_step(model.policy)
    assert_exact_on_sequences(model.policy)
    model.save(tmp_path / "model.zip")
    loaded = RecurrentPPO.load(tmp_path / "model.zip")
    assert loaded.policy.group_spec.same_matrices(model.policy.group_spec)
    assert_exact_step_by_step(loaded.policy)
    obs = np.zeros((1, 3), dtype=np.float32) + 0.3
    action, state = model.predict(obs, deterministic=True)
    action_loaded, state_loaded = loaded.predict(obs, deterministic=True)
    np.testing.assert_allclose(action, action_loaded, atol=1e-6)
    assert state[0].shape == model.policy.lstm_hidden_state_shape  # the public state API is unchanged
    np.testing.assert_allclose(state[0], state_loaded[0], atol=1e-6)


def test_the_log_std_is_shared_by_permuted_actions_and_the_trivial_group_is_torch_lstm():
    model = make("LunarLanderContinuousNoVel-v3")
    policy = model.policy
    assert policy.log_std_index.tolist() == [0, 1]  # main engine alone, the lateral engine alone (sign flipped)
    trivial = GroupSpec.trivial_group(5, 2)
    lstm, reference = EquivariantLSTM(trivial.obs, 12, 2), th.nn.LSTM(5, 12, 2)
    maps = lstm.weights()
    state = {}
    for layer in range(2):
        state[f"weight_ih_l{layer}"], state[f"bias_ih_l{layer}"] = maps[2 * layer]
        state[f"weight_hh_l{layer}"], state[f"bias_hh_l{layer}"] = maps[2 * layer + 1]
    reference.load_state_dict(state)
    x = th.randn(9, 4, 5)
    assert th.allclose(lstm(x)[0], reference(x)[0], atol=1e-6)


def test_the_no_vel_envs_have_their_base_envs_groups_checked_with_their_masks():
    for env_id, base in [("CartPoleNoVel-v1", "CartPole-v1"), ("PendulumNoVel-v1", "Pendulum-v1")]:
        assert find_group(env_id) is find_group(base)
        assert check_symmetry(env_id, n_states=30).verdict == "exact"
    assert find_group("LunarLanderContinuousNoVel-v3") is find_group("LunarLanderContinuous-v3")
    pendulum = find_group("Pendulum-v1")
    swap = np.array([[1.0, 0, 0], [0, 0, 1], [0, 1, 0]])  # mixes the masked angular velocity with sin(theta)
    mixing = GroupSpec([np.eye(3), swap], pendulum.action.matrices, "box", name="mixing")
    report = check_symmetry("PendulumNoVel-v1", mixing, n_states=5)
    assert report.verdict == "broken" and "mask zeroes coordinates [2]" in report.reason


@pytest.mark.parametrize(
    ("env_id", "kwargs", "message"),
    [
        ("CartPoleNoVel-v1", {"lstm_hidden_size": 15}, "lstm_hidden_size=15: hidden layer size 15 is not a positive multiple"),
        ("CartPoleNoVel-v1", {"lstm_kwargs": {"dropout": 0.1}}, "takes no lstm_kwargs (got ['dropout'])"),
        ("MountainCarNoVel-v0", {}, "'MountainCarNoVel-v0' masks the velocities of 'MountainCar-v0', for which no group"),
        ("MountainCar-v0", {}, "no group is registered for 'MountainCar-v0'"),
        ("Reacher-v5", {"group": "Reacher-v5/SO2"}, "works with finite groups"),
    ],
)
def test_bad_input_is_refused_before_training(env_id, kwargs, message):
    with pytest.raises(ValueError) as error:
        RecurrentPPO("EquivMlpLstmPolicy", env_id, n_steps=8, policy_kwargs=kwargs)
    assert message in str(error.value)


def collected(policy: str, **kwargs) -> RecurrentPPO:
    """A model with the symmetric recurrent buffer after one rollout of 2 envs (returns computed, not sampled yet)."""
    env = make_vec_env("CartPoleNoVel-v1", n_envs=2, seed=0)
    options = {"lstm_hidden_size": 16, "net_arch": {"pi": [8], "vf": [8]}, **kwargs}
    model = RecurrentPPO(policy, env, n_steps=64, batch_size=32, n_epochs=1, policy_kwargs=options, seed=0)
    install_rollout_buffer(model)
    _, callback = model._setup_learn(128, None)
    callback.on_training_start(locals(), globals())
    model.collect_rollouts(model.env, callback, model.rollout_buffer, model.n_steps)
    assert model.rollout_buffer.episode_starts[1:].any()  # episodes end inside the rollout
    return model


def test_the_augmented_buffer_recomputes_the_mirrored_states_exactly_for_an_equivariant_policy():
    buffer = collected("EquivMlpLstmPolicy").rollout_buffer
    _, _, p = matrices(buffer._algorithm().policy, 1)
    for name, states in buffer._image_states[0].items():  # an equivariant LSTM's mirrored states are permuted ones
        assert np.abs(states - getattr(buffer, name) @ p.numpy().T).max() < 1e-5, name
    batch = next(buffer.get(32))
    n = len(batch.observations) // 2
    f = buffer.group_spec.obs.matrices[1]
    assert th.allclose(batch.observations[n:], batch.observations[:n] @ th.tensor(np.array(f), dtype=th.float32).T)
    real = batch.mask[:n] > 0  # the steps that are not padding
    assert th.equal(batch.actions[n:][real], 1 - batch.actions[:n][real])  # CartPole's two pushes swap
    for name in ("advantages", "returns", "old_log_prob", "mask", "episode_starts"):
        assert th.equal(getattr(batch, name)[n:], getattr(batch, name)[:n]), name
    n_seq = batch.lstm_states.pi[0].shape[1] // 2
    assert th.allclose(batch.lstm_states.pi[0][:, n_seq:], batch.lstm_states.pi[0][:, :n_seq] @ p.T, atol=1e-5)


def test_the_augmented_buffer_replays_a_plain_policy_over_the_mirrored_observations():
    model = collected("MlpLstmPolicy", enable_critic_lstm=False)
    buffer, policy = model.rollout_buffer, model.policy
    f = th.tensor(np.array(buffer.group_spec.obs.matrices[1]), dtype=th.float32)
    state = (th.zeros(1, 2, 16), th.zeros(1, 2, 16))
    images = buffer._image_states[0]
    with th.no_grad():
        for t in range(buffer.buffer_size):
            assert np.allclose(images["hidden_states_pi"][t], state[0].numpy(), atol=1e-6), t
            obs = th.as_tensor(buffer.observations[t]) @ f.T
            _, state = policy.get_distribution(obs, state, th.as_tensor(buffer.episode_starts[t]))
    assert np.abs(images["hidden_states_pi"] - buffer.hidden_states_pi).max() > 1e-3  # not the stored states
    model.learn(64, reset_num_timesteps=False)  # trains on the doubled minibatches


def test_the_augmented_arm_of_recurrent_ppo_names_its_sequence_buffer():
    from sb3_equivariant.experiments.arms import arm_changes

    changes = arm_changes("augmented", {}, "ppo_lstm")
    assert changes == {
        "policy": "'MlpLstmPolicy'",
        "rollout_buffer_class": "'sb3_equivariant.recurrent_buffer.SymmetricRecurrentRolloutBuffer'",
    }


EXPORTS = [("PendulumNoVel-v1", "EquivMlpLstmPolicy", "onnx"), ("CartPoleNoVel-v1", "EquivMlpLstmPolicy", "torchscript"),
           ("CartPoleNoVel-v1", "MlpLstmPolicy", "onnx")]  # fmt: skip


@pytest.mark.parametrize(("env_id", "policy", "export_format"), EXPORTS)
def test_a_recurrent_policy_exports_one_step_with_its_state(env_id, policy, export_format, tmp_path):
    kwargs = {"policy_kwargs": {"lstm_hidden_size": 16}, "seed": 0}
    model = RecurrentPPO(policy, env_id, n_steps=32, batch_size=32, n_epochs=1, **kwargs)
    model.learn(64)
    errors = export_actor(model, tmp_path / "actor", export_format)  # checked over sequences with episode starts inside
    assert errors["predict_error"] < 1e-6
    if policy == "EquivMlpLstmPolicy":
        assert errors["equivariance_error"] < 1e-6
    else:
        assert np.isnan(errors["equivariance_error"])


def sequences(model, n_seq: int = 4, length: int = 12) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor], th.Tensor]:
    """Observations, random stored states and episode starts of sequences as RecurrentPPO trains on them."""
    rng = np.random.default_rng(3)
    obs = th.tensor(rng.normal(size=(n_seq * length, model.observation_space.shape[0])), dtype=th.float32)
    shape = (1, n_seq, model.policy.lstm_output_dim)
    states = (th.tensor(rng.normal(size=shape), dtype=th.float32), th.tensor(rng.normal(size=shape), dtype=th.float32))
    starts = th.zeros(n_seq, length)
    starts[0, 0], starts[1, 5], starts[3, 11] = 1.0, 1.0, 1.0  # a sequence without a start: only its stored state
    return obs, states, starts.reshape(-1)


def test_the_recurrent_mirror_loss_counts_only_the_steps_from_an_episode_start():
    from sb3_equivariant.policies.recurrent_mirror_loss import recurrent_mirror_loss

    # PyTorch's init rather than SB3's small action heads, so that a plain policy's loss is far from round-off
    kwargs = {"lstm_hidden_size": 16, "ortho_init": False}
    exact = make("PendulumNoVel-v1", ortho_init=False)
    plain = RecurrentPPO("MlpLstmPolicy", "PendulumNoVel-v1", n_steps=32, policy_kwargs=kwargs, seed=0)
    obs, states, starts = sequences(exact)
    # the stored states are not mirrored: before the episode starts, even the exact policy's images would differ
    assert recurrent_mirror_loss(exact.policy, obs, states, starts, exact.policy.group_spec).item() < 1e-10
    obs, states, starts = sequences(plain)
    assert recurrent_mirror_loss(plain.policy, obs, states, starts, exact.policy.group_spec).item() > 1e-4
    assert recurrent_mirror_loss(plain.policy, obs, states, th.zeros_like(starts), exact.policy.group_spec) is None


def test_the_mirror_loss_trains_a_recurrent_policy_and_its_file_keeps_it(tmp_path):
    from sb3_equivariant.experiments.arms import arm_changes

    kwargs = {"lstm_hidden_size": 8, "enable_critic_lstm": False, "mirror_loss_weight": 2.0}
    model = RecurrentPPO("MirrorLossMlpLstmPolicy", "CartPoleNoVel-v1", n_steps=64, batch_size=64, n_epochs=2,
                         policy_kwargs=kwargs, seed=0)  # fmt: skip
    before = th.nn.utils.parameters_to_vector(model.policy.parameters()).detach().clone()
    model.learn(128)
    assert np.isfinite(model.policy.last_mirror_loss) and model.policy.last_mirror_loss > 0
    assert not th.equal(th.nn.utils.parameters_to_vector(model.policy.parameters()), before)
    model.save(tmp_path / "model")
    loaded = RecurrentPPO.load(tmp_path / "model")
    assert (loaded.policy.mirror_loss_weight, loaded.policy.lstm_output_dim, loaded.policy.enable_critic_lstm) == (
        2.0,
        8,
        False,
    )
    assert arm_changes("mirror-loss", {}, "ppo_lstm") == {"policy": "'MirrorLossMlpLstmPolicy'"}

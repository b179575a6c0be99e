"""
CrossQ's ``EquivMlpPolicy``: batch renormalisation whose statistics stay symmetric (with the one-element group it is
sb3-contrib's ``BatchRenorm1d``), an equivariant actor and invariant critics in training mode (batch statistics) and
evaluation mode (running statistics), at initialisation, after learning and after reload; the plain policy is not; a
rotation group is refused; the metrics, export and the comparison's arms take CrossQ.
"""

import copy

import numpy as np
import pytest
import torch as th
from sb3_contrib import CrossQ
from sb3_contrib.common.torch_layers import BatchRenorm1d

import sb3_equivariant  # noqa: F401
from sb3_equivariant.buffers import SymmetricReplayBuffer
from sb3_equivariant.errors import UserError
from sb3_equivariant.experiments.arms import arm_changes
from sb3_equivariant.export import export_actor
from sb3_equivariant.groups import Representation
from sb3_equivariant.metrics import policy_equivariance_error, q_invariance_error
from sb3_equivariant.nn import EquivariantBatchRenorm, EquivariantMLP, RenormMLP, RenormSettings
from sb3_equivariant.nn.relaxed import plain_representation
from sb3_equivariant.nn.renorm import invariant_signs
from sb3_equivariant.policies.crossq import EquivCrossQPolicy

ENV = "Walker2d-v5"  # legs swapped: orbits of two coordinates, whose means are not zero
#: Small networks; a warm-up of 5 training calls, so that the renormalisation's correction (r, d) is used early
SMALL = dict(
    learning_starts=60,
    batch_size=32,
    buffer_size=2_000,
    policy_kwargs=dict(net_arch=dict(pi=[16, 16], qf=[32, 32]), renorm_warmup_steps=5),
    seed=0,
)


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread: these small networks gain nothing from more, and the tests share two cores."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def c2_representation() -> Representation:
    """C2 on 4 coordinates: 0 and 1 swapped with a sign flip (invariant vector (1, -1)), 2 negated, 3 kept."""
    mirror = np.array([[0, -1, 0, 0], [-1, 0, 0, 0], [0, 0, -1, 0], [0, 0, 0, 1]], dtype=float)
    return Representation(np.stack([np.eye(4), mirror]), np.array([[0, 1], [1, 0]]), "c2")


def test_invariant_signs():
    assert invariant_signs(c2_representation()).tolist() == [1, -1, 0, 1]
    regular = c2_representation().regular()
    assert invariant_signs(regular).tolist() == [1, 1]


def test_the_one_element_group_is_crossqs_batch_renorm():
    th.manual_seed(0)
    ours = EquivariantBatchRenorm(plain_representation(5), settings=RenormSettings(momentum=0.1, warmup_steps=3))
    theirs = BatchRenorm1d(5, momentum=0.1, warmup_steps=3)
    with th.no_grad():
        ours.scale.normal_(), ours.bias.normal_()
        theirs.scale.copy_(ours.scale), theirs.bias.copy_(ours.bias)
    for _ in range(8):  # through the warm-up and past it: r and d, clipped (a batch far from the running statistics)
        x = (th.randn(32, 5) * 4 + th.randn(5) * 3).requires_grad_()
        ours_out, theirs_out = ours(x), theirs(x)
        assert th.allclose(ours_out, theirs_out, atol=2e-6)
        grad_ours, grad_theirs = (th.autograd.grad(out.square().sum(), x)[0] for out in (ours_out, theirs_out))
        assert th.allclose(grad_ours, grad_theirs, atol=1e-5)
        assert th.allclose(ours.ra_mean, theirs.ra_mean, atol=1e-6) and th.allclose(ours.ra_var, theirs.ra_var, atol=1e-6)
    assert ours.steps == theirs.steps == 8
    ours.eval(), theirs.eval()
    x = th.randn(16, 5)
    assert th.allclose(ours(x), theirs(x), atol=1e-6)


def assert_commutes(layer: EquivariantBatchRenorm, rep: Representation, channels: int, x: th.Tensor) -> None:
    """``layer(rho(g) x) = rho(g) layer(x)`` for every g, each call from the layer's present state."""
    reference = copy.deepcopy(layer)(x)
    for matrix in rep.matrices:
        block = th.as_tensor(np.kron(np.eye(channels), matrix), dtype=th.float32)
        got = copy.deepcopy(layer)(x @ block.T)
        assert (got - reference @ block.T).abs().max().item() < 1e-5


@pytest.mark.parametrize("regular", [False, True], ids=["signed", "regular"])
def test_batch_renorm_commutes_with_the_representation(regular):
    rep = c2_representation()
    rep = rep.regular() if regular else rep
    channels = 3
    layer = EquivariantBatchRenorm(rep, channels, RenormSettings(momentum=0.2, warmup_steps=2))
    with th.no_grad():
        layer.scale.normal_(), layer.bias.normal_()
    offset = th.randn(rep.dim * channels) * 3
    for _ in range(6):  # warm-up, then renormalised with the running statistics
        x = th.randn(64, rep.dim * channels) * 2 + offset
        assert_commutes(layer, rep, channels, x)
        layer(x)
    assert layer.steps == 6 and layer.ra_mean.abs().max() > 0.1  # the statistics moved
    if not regular:  # coordinate 2 is negated by the mirror: its mean and shift are zero
        assert th.all(layer.ra_mean[layer.field[2 :: rep.dim]] == 0) and th.all(layer.ra_mean[layer.field[:: rep.dim]] != 0)
    layer.eval()
    assert_commutes(layer, rep, channels, th.randn(16, rep.dim * channels) + offset)


def test_batch_renorm_refuses_what_does_not_commute():
    turn = np.array([[0.6, -0.8], [0.8, 0.6]])
    rep = Representation(np.stack([np.eye(2), turn, turn @ turn]), np.zeros((3, 3), dtype=np.int64), "turn")
    with pytest.raises(ValueError, match="needs a signed-permutation representation"):
        EquivariantBatchRenorm(rep)
    layer = EquivariantBatchRenorm(plain_representation(3))
    with pytest.raises(ValueError, match=r"takes \(batch, 3\) inputs"):
        layer(th.zeros(4, 2))
    with pytest.raises(ValueError, match="a batch of at least 2"):
        layer(th.zeros(1, 3))


def inputs(spec, n: int = 64, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    obs = rng.normal(scale=1.5, size=(n, spec.obs_dim)) + rng.normal(size=spec.obs_dim)
    return obs.astype(np.float32), rng.uniform(-1, 1, size=(n, spec.action_dim)).astype(np.float32)


def outputs(policy, obs: np.ndarray, actions: np.ndarray) -> dict[str, th.Tensor]:
    """What transforms with G (action, mean), abs(G) (std) or stays invariant (every critic's Q)."""
    obs_t, act_t = th.as_tensor(obs), th.as_tensor(actions)
    with th.no_grad():
        mean, log_std, _ = policy.actor.get_action_dist_params(obs_t)
        return {
            "action": policy.actor(obs_t, True),
            "mean": mean,
            "std": log_std.exp(),
            "critic": th.cat(policy.critic(obs_t, act_t), dim=1),
        }


def assert_exact(policy, training: bool) -> None:
    """
    Exact in one mode: in training mode every call uses the batch's statistics and updates the running ones, so each
    batch is given to the policy in the same state.
    """
    spec = policy.group_spec
    policy.set_training_mode(training)
    state = copy.deepcopy(policy.state_dict())
    obs, actions = inputs(spec)
    reference = outputs(policy, obs, actions)
    for g in range(spec.order):
        policy.load_state_dict(state)
        got = outputs(policy, spec.transform_obs(g, obs), spec.transform_action(g, actions))
        for key, value in got.items():
            rep = spec.abs_action.matrices[g] if key == "std" else spec.action.matrices[g]
            expected = reference[key] if key == "critic" else reference[key] @ th.tensor(rep, dtype=th.float32).T
            assert (value - expected).abs().max().item() <= 1e-5 * (1 + expected.abs().max().item()), (key, training)
    policy.load_state_dict(state)


def renorms(policy) -> list[EquivariantBatchRenorm]:
    return [m for m in policy.modules() if isinstance(m, EquivariantBatchRenorm)]


def test_exact_in_both_modes_at_initialisation_after_learning_and_after_reload(tmp_path):
    model = CrossQ("EquivMlpPolicy", ENV, **SMALL)
    assert isinstance(model.policy, EquivCrossQPolicy) and isinstance(model.actor.net, RenormMLP)
    assert len(renorms(model.actor)) == 3 and len(renorms(model.critic)) == 2 * 3  # one before each layer
    assert all(norm.settings == RenormSettings(warmup_steps=5) for norm in renorms(model.policy))
    for training in (True, False):
        assert_exact(model.policy, training)
    model.learn(150)
    norms = renorms(model.policy)
    assert all(norm.steps > 5 for norm in norms)  # past the warm-up: renormalised with the running statistics
    assert min(norm.ra_mean.abs().max().item() for norm in norms) > 1e-3
    for training in (True, False):
        assert_exact(model.policy, training)

    model.save(tmp_path / "model.zip")
    loaded = CrossQ.load(tmp_path / "model.zip", device="cpu")
    assert type(loaded.policy) is EquivCrossQPolicy
    for ours, theirs in zip(renorms(model.policy), renorms(loaded.policy)):
        assert th.equal(ours.ra_mean, theirs.ra_mean) and th.equal(ours.ra_var, theirs.ra_var)
        assert ours.steps == theirs.steps and ours.settings == theirs.settings
    model.policy.set_training_mode(False)
    loaded.policy.set_training_mode(False)
    obs, actions = inputs(model.policy.group_spec, seed=1)
    before, after = outputs(model.policy, obs, actions), outputs(loaded.policy, obs, actions)
    assert all(th.equal(before[key], after[key]) for key in before)
    for training in (True, False):
        assert_exact(loaded.policy, training)


def test_crossq_sets_the_renormalisation_apart():
    """CrossQ's set_bn_training_mode switches the renormalisation alone, as its training step needs."""
    model = CrossQ("EquivMlpPolicy", ENV, **SMALL)
    model.policy.set_training_mode(True)
    model.critic.set_bn_training_mode(False)
    assert model.critic.training and not any(norm.training for norm in renorms(model.critic))
    assert all(norm.training for norm in renorms(model.actor))


def test_without_batch_norm_and_with_other_settings():
    kwargs = dict(net_arch=dict(pi=[16], qf=[32]), batch_norm=False)
    model = CrossQ("EquivMlpPolicy", ENV, policy_kwargs=kwargs, seed=0)
    assert not renorms(model.policy) and type(model.actor.net) is EquivariantMLP
    assert_exact(model.policy, True)
    kwargs = dict(net_arch=[16], batch_norm_momentum=0.1, batch_norm_eps=0.01, renorm_warmup_steps=7)
    model = CrossQ("EquivMlpPolicy", ENV, policy_kwargs=kwargs)
    assert {norm.settings for norm in renorms(model.policy)} == {RenormSettings(0.1, 0.01, 7)}


def test_the_metrics_measure_crossq_and_the_plain_policy_is_not_equivariant():
    obs, actions = inputs(CrossQ("EquivMlpPolicy", ENV, **SMALL).policy.group_spec, seed=2)
    equiv = CrossQ("EquivMlpPolicy", ENV, **SMALL).learn(100)
    plain = CrossQ("MlpPolicy", ENV, **SMALL).learn(100)
    equiv.policy.set_training_mode(True)  # as learn leaves it; the metrics measure in evaluation mode, as predict runs
    state = copy.deepcopy(equiv.policy.state_dict())
    assert policy_equivariance_error(equiv, obs) < 1e-6
    assert q_invariance_error(equiv, obs, actions) < 1e-5
    assert equiv.policy.training and all(norm.training for norm in renorms(equiv.policy))
    assert all(th.equal(value, equiv.policy.state_dict()[key]) for key, value in state.items())  # running stats kept
    assert policy_equivariance_error(plain, obs) > 1e-3
    assert q_invariance_error(plain, obs, actions) > 1e-3


def test_a_rotation_group_is_refused_in_one_line():
    with pytest.raises(UserError, match=r"^CrossQ's EquivMlpPolicy takes finite groups, and 'Reacher-v5/SO2' is the") as e:
        CrossQ("EquivMlpPolicy", "Reacher-v5", policy_kwargs=dict(group="Reacher-v5/SO2"))
    assert "group='Reacher-v5/C4'" in str(e.value) and "\n" not in str(e.value)
    CrossQ("EquivMlpPolicy", "Reacher-v5", policy_kwargs=dict(group="Reacher-v5/C4", net_arch=[16]))


def test_use_sde_refused():
    with pytest.raises(ValueError, match="use_sde=True"):
        CrossQ("EquivMlpPolicy", ENV, use_sde=True)


def test_export_and_the_comparisons_arms(tmp_path):
    model = CrossQ("EquivMlpPolicy", "InvertedPendulum-v5", **SMALL).learn(80)
    errors = export_actor(model, tmp_path / "actor.pt", "torchscript")
    assert errors["predict_error"] < 1e-5 and errors["equivariance_error"] < 1e-5
    assert arm_changes("EquivMlpPolicy", {}, "crossq") == {"policy": "'EquivMlpPolicy'"}
    assert arm_changes("MlpPolicy", {}, "crossq") == {"policy": "'MlpPolicy'"}
    augmented = arm_changes("augmented", {}, "crossq")
    assert augmented == {"policy": "'MlpPolicy'", "replay_buffer_class": "'sb3_equivariant.buffers.SymmetricReplayBuffer'"}
    model = CrossQ("MlpPolicy", "InvertedPendulum-v5", replay_buffer_class=SymmetricReplayBuffer, **SMALL).learn(80)
    assert model.replay_buffer.size() == 2 * 80  # every transition with its mirror image

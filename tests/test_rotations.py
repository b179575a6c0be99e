"""
Continuous rotation groups (SO(2), O(2)) by canonical frames: the declaration and its validation, the checker at random
angles, policies exact at every angle (random weights, after training, after save/load, exported), and the refusals of
the components that work with finite groups only.
"""

import warnings
from unittest.mock import patch

import numpy as np
import pytest
import torch as th
import yaml
from point_mass import MIRROR, point_mass_group
from processes import cli, zoo_train
from sb3_contrib import TQC
from stable_baselines3 import A2C, PPO, SAC, TD3
from stable_baselines3.common.env_util import make_vec_env

from sb3_equivariant.buffers import SymmetricReplayBuffer
from sb3_equivariant.callbacks import EquivarianceCallback
from sb3_equivariant.groups import RotationSpec, check_symmetry, get_group, list_groups
from sb3_equivariant.metrics import (
    off_grid_equivariance_error,
    policy_equivariance_error,
    q_invariance_error,
    value_invariance_error,
)
from sb3_equivariant.nn import CanonicalFrame, PairTurn

#: Angles far from any grid, and near the identity, besides the random ones the metrics draw
ODD_ANGLES = np.array([1e-3, 0.123, 1.0, np.e, np.pi, 4.321, 2 * np.pi - 1e-3])


def reacher_states(n: int = 128, seed: int = 0) -> np.ndarray:
    """Reacher observations: random angles of both joints (unit angle pairs), random positions and velocities."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, size=(n, 2))
    obs = rng.normal(scale=0.3, size=(n, 10))
    obs[:, 0], obs[:, 1], obs[:, 2], obs[:, 3] = np.cos(q[:, 0]), np.cos(q[:, 1]), np.sin(q[:, 0]), np.sin(q[:, 1])
    return obs.astype(np.float32)


def point_mass_states(n: int = 128, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(scale=0.7, size=(n, 6)).astype(np.float32)


# ------------------------------------------------------------------------------------------------ the declaration
def test_registry_has_reacher_rotations():
    names = set(list_groups())
    for version in ("v4", "v5"):
        assert {f"Reacher-{version}/SO2", f"Reacher-{version}/O2"} <= names
    so2, o2 = get_group("Reacher-v5/SO2"), get_group("Reacher-v5/O2")
    assert isinstance(so2, RotationSpec) and so2.group_name == "SO(2)" and so2.inner.order == 1
    assert o2.group_name == "O(2)" and o2.inner.order == 2 and not so2.frame_can_vanish
    assert get_group("Reacher-v4/SO2").obs_dim == 11
    # a rotation by theta then by phi is the rotation by theta + phi, and by 2 pi the identity
    np.testing.assert_allclose(so2.rotation(0.4) @ so2.rotation(1.1), so2.rotation(1.5), atol=1e-12)
    np.testing.assert_allclose(so2.rotation(2 * np.pi), np.eye(10), atol=1e-12)
    # the reflection reverses rotations: sigma R(theta) sigma = R(-theta), on observations and simulator states
    reflected = o2.element(0.0, reflected=True)
    for what, turn in (("observation", o2.rotation), ("simulator-state", o2.state_rotation)):
        np.testing.assert_allclose(reflected[what] @ turn(0.7) @ reflected[what], turn(-0.7), atol=1e-12)


@pytest.mark.parametrize(
    "changes, message",
    [
        (dict(obs_vectors=[(0, 1), (1, 3), (4, 5)]), r"observation index 1 is in pairs \(0, 1\) and \(1, 3\)"),
        (dict(obs_vectors=[(0, 1), (2, 3), (4, 6)]), r"observation pair \(4, 6\) needs two different indices below"),
        (dict(obs_vectors=[(0, 1), (2, 2), (4, 5)]), r"observation pair \(2, 2\)"),
        (dict(obs_vectors=[(0, 1), (2, 3)]), r"the frame \(4, 5\) is not one of the declared observation pairs"),
        (dict(action_vectors=[(0, 2)]), r"action pair \(0, 2\) needs two different indices"),
        (dict(obs_vectors=[(0, 1, 2), (4, 5)]), r"observation pair \(0, 1, 2\) is not two integer indices"),
        (dict(state_pairs=[(0, 1), (2, 3), (4, 7)]), r"simulator-state pair \(4, 7\)"),
        (dict(simulator=None), "simulator and state_dim must be given together"),
        (dict(frame=(4, 5, 6)), r"frame pair \(4, 5, 6\) is not two integer indices"),
    ],
)
def test_wrong_declarations_are_refused_with_the_block_named(changes, message):
    with pytest.raises(ValueError, match=message):
        point_mass_group(**changes)


def test_wrong_reflections_are_refused():
    with pytest.raises(ValueError, match=r"does not keep x and negate y of the rotating observation pair \(2, 3\)"):
        point_mass_group(reflection=True, reflection_obs=np.diag([1.0, -1.0, -1.0, 1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="reflection_obs and reflection_action together"):
        point_mass_group(reflection_obs=MIRROR)
    with pytest.raises(ValueError, match="needs reflection_state"):
        point_mass_group(reflection=True, reflection_state=None)
    with pytest.raises(ValueError, match="not a signed permutation"):
        point_mass_group(reflection=True, reflection_action=np.array([[0.6, 0.8], [0.8, -0.6]]))
    with pytest.raises(ValueError, match="Discrete actions cannot rotate"):
        point_mass_group(action_type="discrete")


def test_spaces_are_checked():
    import gymnasium as gym
    from gymnasium import spaces

    group = point_mass_group()
    env = gym.make("PointMass-v0")
    group.check_spaces(env.observation_space, env.action_space)
    box = spaces.Box(low=np.array([-1.0, -2.0]), high=np.array([1.0, 2.0]))
    with pytest.raises(ValueError, match=r"rotating action pair \(0, 1\) has bounds"):
        group.check_spaces(env.observation_space, box)
    with pytest.raises(ValueError, match="acts on 6-dimensional observations"):
        group.check_spaces(spaces.Box(-1, 1, (5,)), env.action_space)


def test_records_round_trip():
    for group in (get_group("Reacher-v5/O2"), point_mass_group(), point_mass_group(reflection=True)):
        again = RotationSpec.from_record(group.to_record())
        assert again.same_matrices(group) and again.to_record() == group.to_record()
        np.testing.assert_array_equal(again.rotation(0.3), group.rotation(0.3))


# ------------------------------------------------------------------------------------------------ the checker
@pytest.mark.parametrize(
    "env_id, group",
    [
        ("Reacher-v5", "Reacher-v5/SO2"),
        ("Reacher-v5", "Reacher-v5/O2"),
        ("Reacher-v4", "Reacher-v4/O2"),
        ("PointMass-v0", None),
    ],
)
def test_rotations_are_exact_symmetries_at_random_angles(env_id, group):
    spec = point_mass_group(reflection=True) if group is None else group
    report = check_symmetry(env_id, spec, n_states=25)
    assert report.verdict == "exact" and report.n_comparisons == 25 * 8, str(report)


def test_a_rotation_group_without_a_simulator_is_unchecked_with_its_reason():
    group = point_mass_group(simulator=None, state_dim=None, unchecked_reason="the goal is drawn outside the state")
    report = check_symmetry("PointMass-v0", group, n_states=5)
    assert report.verdict == "unchecked" and "the goal is drawn outside the state" in report.reason
    report = check_symmetry("PointMass-v0", point_mass_group(simulator=None, state_dim=None), n_states=5)
    assert report.verdict == "unchecked" and "state_pairs=" in report.reason


def reacher_so2(**changes) -> RotationSpec:
    options = dict(
        obs_dim=10,
        action_dim=2,
        frame=(0, 2),
        obs_angles=[(0, 2)],
        obs_vectors=[(4, 5), (8, 9)],
        name="wrong",
        simulator="mujoco",
        state_dim=9,
        state_angles=(0,),
        state_pairs=[(0, 1), (3, 4), (7, 8)],
    )
    options.update(changes)
    return RotationSpec(**options)


def test_a_wrongly_signed_rotation_is_reported_broken_with_its_block():
    # the fingertip-target vector declared (y, x): it turns the other way
    report = check_symmetry("Reacher-v5", reacher_so2(obs_vectors=[(4, 5), (9, 8)]), n_states=25)
    assert report.verdict == "broken" and "of the rotating pair (9, 8)" in report.reason, str(report)
    # the target declared invariant: the observation of the rotated state disagrees before any step
    report = check_symmetry("Reacher-v5", reacher_so2(obs_vectors=[(8, 9)]), n_states=25)
    assert report.verdict == "broken" and "disagree" in report.reason, str(report)
    # joint velocities declared a rotating pair: they do not rotate
    report = check_symmetry("Reacher-v5", reacher_so2(obs_vectors=[(4, 5), (6, 7), (8, 9)]), n_states=25)
    assert report.verdict == "broken", str(report)
    # the point mass's force turned the wrong way
    report = check_symmetry("PointMass-v0", point_mass_group(action_vectors=[(1, 0)]), n_states=25)
    assert report.verdict == "broken" and "rotating pair" in report.reason, str(report)


# ------------------------------------------------------------------------------------------------ policies
MODELS = [
    (PPO, "Reacher-v5", "Reacher-v5/SO2"),
    (A2C, "Reacher-v5", "Reacher-v5/O2"),
    (SAC, "Reacher-v5", "Reacher-v5/SO2"),
    (SAC, "Reacher-v5", "Reacher-v5/O2"),
    (TD3, "Reacher-v5", "Reacher-v5/O2"),
    (TQC, "Reacher-v5", "Reacher-v5/SO2"),
    (PPO, "PointMass-v0", "PointMass/O2"),
    (SAC, "PointMass-v0", "PointMass/SO2"),
    (TD3, "PointMass-v0", "PointMass/SO2"),
]


def group_of(name: str) -> RotationSpec:
    return point_mass_group(reflection=name.endswith("O2")) if name.startswith("PointMass") else get_group(name)


def make(algo, env_id: str, group: str, **kwargs):
    th.manual_seed(0)
    options = dict(policy_kwargs=dict(net_arch=[32, 32], group=group_of(group)), seed=0)
    if algo in (PPO, A2C):
        options.update(n_steps=64) if algo is A2C else options.update(n_steps=64, batch_size=32, n_epochs=2)
    else:
        options.update(learning_starts=50, buffer_size=2_000, batch_size=32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the point mass's frame is a vector: said, tested below
        return algo("EquivMlpPolicy", env_id, **options, **kwargs)


def errors(model, obs: np.ndarray) -> list[float]:
    rng = np.random.default_rng(1)
    if isinstance(model, (PPO, A2C)):
        second = value_invariance_error(model, obs)
    else:
        second = q_invariance_error(model, obs, rng.uniform(-1, 1, size=(len(obs), 2)).astype(np.float32))
    return [
        policy_equivariance_error(model, obs),
        off_grid_equivariance_error(model, obs),
        off_grid_equivariance_error(model, obs, angles=ODD_ANGLES),
        second,
    ]


@pytest.mark.parametrize("algo, env_id, group", MODELS, ids=[f"{a.__name__}-{g}" for a, _, g in MODELS])
def test_policies_exact_at_every_angle(algo, env_id, group, tmp_path):
    model = make(algo, env_id, group)
    obs = reacher_states() if env_id == "Reacher-v5" else point_mass_states()
    assert max(errors(model, obs)) < 1e-6, errors(model, obs)
    # the actions move: the canonical frame does not make the policy constant
    plain_moves = np.abs(model.predict(obs[:1], deterministic=True)[0] - model.predict(obs[1:2], deterministic=True)[0])
    assert plain_moves.max() > 0
    model.learn(200)
    trained = errors(model, obs)
    assert max(trained) < 1e-6, trained
    model.save(tmp_path / "model")
    loaded = algo.load(tmp_path / "model")
    assert isinstance(loaded.policy.group_spec, RotationSpec) and loaded.policy.group_spec.same_matrices(group_of(group))
    assert max(errors(loaded, obs)) < 1e-6
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])


def test_rotating_actions_turn_with_the_observation():
    model = make(SAC, "PointMass-v0", "PointMass/SO2")
    obs = point_mass_states(16)
    group = point_mass_group()
    action = model.predict(obs, deterministic=True)[0]
    for theta in ODD_ANGLES:
        turned = model.predict((obs @ group.rotation(theta).T).astype(np.float32), deterministic=True)[0]
        np.testing.assert_allclose(turned, action @ group.action_rotation(theta).T, atol=1e-6)
    # a plain network does not turn its actions
    plain = SAC("MlpPolicy", "PointMass-v0", policy_kwargs=dict(net_arch=[32, 32]), seed=0)
    assert policy_equivariance_error(plain, obs, group=group) > 1e-3


@pytest.mark.parametrize("group", ["PointMass/SO2", "PointMass/O2"])
def test_critics_read_their_whole_input_in_the_observations_frame(group):
    # the canonical observation and the action turned into its frame: bit for bit the frame of cat([obs, action])
    model = make(SAC, "PointMass-v0", group)
    spec = model.policy.group_spec
    obs = th.as_tensor(point_mass_states(32))
    actions = th.as_tensor(np.random.default_rng(2).uniform(-1, 1, size=(32, 2)).astype(np.float32))
    shifted = [(x + spec.obs_dim, y + spec.obs_dim) for x, y in spec.action_pairs]
    whole = CanonicalFrame(spec.frame, [*spec.obs_pairs, *shifted], spec.obs_dim + spec.action_dim)
    for critic in (model.policy.critic, model.policy.critic_target):
        assert th.equal(critic._q_input(obs, actions), whole(th.cat([obs, actions], dim=1))[0])
    _, cos, sin = model.policy.critic.frame(obs)
    back = PairTurn(spec.action_pairs, spec.action_dim)
    np.testing.assert_allclose(back(model.policy.critic.action_turn(actions, cos, sin), cos, sin), actions, atol=1e-6)


def test_a_recalling_frame_gives_the_same_results_for_the_same_bits_only():
    frame = CanonicalFrame((4, 5), [(0, 1), (4, 5)], 6, recall=2)
    fresh = CanonicalFrame((4, 5), [(0, 1), (4, 5)], 6)
    array = point_mass_states(16)
    x, other = th.from_numpy(array), th.as_tensor(point_mass_states(16, seed=1))
    first = frame(x)
    assert frame(x.clone()) is first  # the same bits: the kept results
    frame(other)
    assert frame(x) is first  # two inputs are kept
    array[3, 4] += 1.0  # a write torch does not see, through a NumPy view
    changed = frame(x)
    assert changed is not first
    for got, want in zip(changed, fresh(x)):
        assert th.equal(got, want)
    x[0, 0] = 0.0
    zero = frame(x)
    x[0, 0] = -0.0  # the same value, other bits: worked out again
    assert frame(x) is not zero
    # a gradient to the input is never served from the kept results
    wanted = x.clone().requires_grad_(True)
    canonical = frame(wanted)[0]
    assert canonical.requires_grad
    canonical.sum().backward()
    assert wanted.grad is not None
    with th.inference_mode():
        frame(x.clone())  # not kept: inference tensors cannot enter a later graph
    assert not any(results[0].is_inference() for _, _, results in frame._recent)
    frame.eval()  # acting reads each observation once: nothing is kept or served
    assert frame(x) is not frame(x)
    frame.train()
    assert frame(x) is frame(x)


@pytest.mark.parametrize("algo", [SAC, TD3, TQC])
def test_off_policy_networks_share_one_recalling_frame(algo):
    model = make(algo, "Reacher-v5", "Reacher-v5/O2")
    frames = {id(m) for m in model.policy.modules() if isinstance(m, CanonicalFrame)}
    assert len(frames) == 1 and model.policy.critic.frame.recall == 2
    model.learn(100)
    assert max(errors(model, reacher_states())) < 1e-6
    # a gradient step reads two batches (the observations and the next ones): two frames worked out, not one per read
    worked = []
    canonical = CanonicalFrame._canonical
    with patch.object(CanonicalFrame, "_canonical", lambda self, x: worked.append(x) or canonical(self, x)):
        model.train(gradient_steps=4, batch_size=32)
    assert len(worked) == 8


def test_a_vanishing_frame_is_said_at_construction_and_defined_there():
    with pytest.warns(UserWarning, match=r"the frame pair \(4, 5\) is a vector, which is zero at the origin"):
        model = PPO("EquivMlpPolicy", "PointMass-v0", policy_kwargs=dict(group=point_mass_group()), n_steps=64)
    obs = point_mass_states(8)
    obs[:, 4:] = 0.0  # the goal at the origin: no frame
    action = model.predict(obs, deterministic=True)[0]
    np.testing.assert_array_equal(action, 0.0)  # no direction to push in: the rotating action is zero, not NaN
    values = model.policy.predict_values(model.policy.obs_to_tensor(obs)[0])
    assert th.isfinite(values).all()
    assert policy_equivariance_error(model, obs) < 1e-6 and value_invariance_error(model, obs) < 1e-6
    # next to the origin (pairs whose squares underflow, and not) the policy stays exact and finite
    for tiny in (1e-25, 1e-19, 1e-6):
        obs[:, 4] = tiny
        assert policy_equivariance_error(model, obs) < 1e-6 and value_invariance_error(model, obs) < 1e-6
        assert np.isfinite(model.predict(obs, deterministic=True)[0]).all()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an angle pair is defined everywhere: nothing to say
        SAC("EquivMlpPolicy", "Reacher-v5", policy_kwargs=dict(group="Reacher-v5/SO2", net_arch=[16, 16]))


def test_o2_policy_std_and_ppo_pairs_share_one_std():
    model = make(PPO, "PointMass-v0", "PointMass/SO2")
    assert model.policy.log_std.numel() == 1  # the force's two entries rotate into each other: one std
    model = make(PPO, "Reacher-v5", "Reacher-v5/SO2")
    assert model.policy.log_std.numel() == 2  # torques do not rotate


def test_callback_logs_the_any_angle_error(tmp_path):
    model = make(SAC, "Reacher-v5", "Reacher-v5/SO2")
    callback = EquivarianceCallback(eval_freq=100, off_grid=True, log_path=str(tmp_path / "eq.csv"))
    model.learn(200, callback=callback)
    assert callback.history and all(h["policy_off_grid"] < 1e-6 and h["policy"] < 1e-6 for h in callback.history)


def test_components_for_finite_groups_refuse_rotations():
    with pytest.raises(ValueError, match="RelaxedEquivMlpPolicy works with finite groups, and 'Reacher-v5/SO2' is the"):
        SAC("RelaxedEquivMlpPolicy", "Reacher-v5", policy_kwargs=dict(group="Reacher-v5/SO2"))
    with pytest.raises(ValueError, match="works with finite groups"):
        SAC(
            "MlpPolicy",
            "Reacher-v5",
            replay_buffer_class=SymmetricReplayBuffer,
            replay_buffer_kwargs=dict(group="Reacher-v5/SO2"),
        )
    with pytest.raises(ValueError, match="works with finite groups"):
        PPO("MirrorLossMlpPolicy", "Reacher-v5", policy_kwargs=dict(group="Reacher-v5/O2"))


def test_vec_env_of_several_envs():
    env = make_vec_env("PointMass-v0", n_envs=2, seed=0)
    model = SAC(
        "EquivMlpPolicy",
        env,
        policy_kwargs=dict(group=point_mass_group(reflection=True), net_arch=[16, 16]),
        learning_starts=20,
        batch_size=16,
    )
    model.learn(60)
    assert policy_equivariance_error(model, point_mass_states(32)) < 1e-6


# ------------------------------------------------------------------------------------------------ export, YAML, compare
@pytest.mark.parametrize("kind", ["torchscript", "onnx"])
@pytest.mark.parametrize("algo, env_id, group", [(SAC, "PointMass-v0", "PointMass/O2"), (PPO, "Reacher-v5", "Reacher-v5/SO2")])
def test_exported_actors_carry_the_canonical_frame(algo, env_id, group, kind, tmp_path):
    from sb3_equivariant.export import export_actor, verify

    model = make(algo, env_id, group)
    model.learn(100)
    path = tmp_path / f"actor.{'pt' if kind == 'torchscript' else 'onnx'}"
    errors = export_actor(model, path, kind)  # checked against predict, and at random angles, before it is kept
    assert errors["predict_error"] < 1e-5 and errors["equivariance_error"] < 1e-5
    assert verify(model, path, kind, n=64, seed=5)["equivariance_error"] < 1e-5


@pytest.mark.slow
def test_yaml_training_with_a_rotation_group(tmp_path):
    entry = {
        "n_timesteps": 300,
        "policy": "EquivMlpPolicy",
        "learning_starts": 100,
        "batch_size": 32,
        "policy_kwargs": "dict(net_arch=[16, 16], group='Reacher-v5/O2')",
    }
    (tmp_path / "conf.yml").write_text(yaml.safe_dump({"Reacher-v5": entry}))
    done = zoo_train(
        "--algo", "sac", "--env", "Reacher-v5", "-conf", "conf.yml", "--eval-freq", "-1", "-f", "logs", cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr[-3000:]
    model = SAC.load(tmp_path / "logs" / "sac" / "Reacher-v5_1" / "Reacher-v5.zip", device="cpu")
    assert model.policy.group_spec.name == "Reacher-v5/O2"
    assert off_grid_equivariance_error(model, reacher_states()) < 1e-6


@pytest.mark.slow
def test_compare_arm_with_a_rotation_group(tmp_path):
    arm = "EquivMlpPolicy:Reacher-v5/SO2"
    done = cli("compare", "--algo", "sac", "--env", "Reacher-v5", "--policies", arm, "--seeds", "1", "--timesteps", "1200",
               "--eval-freq", "600", "--eval-episodes", "1", "--out", "out", cwd=tmp_path, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    summary = (tmp_path / "out" / "summary.md").read_text()
    lines = summary.splitlines()
    header = next(line for line in lines if line.startswith("| arm |"))
    row = next(line for line in lines if line.startswith(f"| {arm} |"))
    cells = dict(zip((c.strip() for c in header.strip("|").split("|")), (c.strip() for c in row.strip("|").split("|"))))
    # the off-grid column of a continuous rotation group is its error at random angles
    assert float(cells["policy equivariance error"]) < 1e-6 and float(cells["off-grid policy error"]) < 1e-6, cells

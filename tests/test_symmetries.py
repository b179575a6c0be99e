"""
The built-in groups beyond the mirrors of CartPole and InvertedPendulum: Reacher (C_N of SO(2)), Pendulum, Acrobot,
InvertedDoublePendulum, LunarLander.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from sb3_contrib import TQC
from stable_baselines3 import PPO, SAC, TD3

from sb3_equivariant.callbacks import EquivarianceCallback
from sb3_equivariant.errors import UserError
from sb3_equivariant.experiments.arms import arm_changes
from sb3_equivariant.groups import GroupSpec, check_symmetry, get_group
from sb3_equivariant.groups.registry import reacher_group
from sb3_equivariant.groups.simulator import Simulator
from sb3_equivariant.groups.spec import rotation_matrix
from sb3_equivariant.metrics import (
    off_grid_angles,
    off_grid_equivariance_error,
    policy_equivariance_error,
    q_invariance_error,
    value_invariance_error,
)

CHECKED = [
    "Reacher-v5/C4",
    "Reacher-v5/C8",
    "Reacher-v4/C4",
    "Reacher-v4/C8",
    "Pendulum-v1",
    "Acrobot-v1",
    "InvertedDoublePendulum-v5",
    "InvertedDoublePendulum-v4",
]


def env_of(name: str) -> str:
    return name.split("/")[0]


@pytest.mark.parametrize("name", CHECKED)
def test_builtin_spec_is_an_exact_symmetry(name):
    report = check_symmetry(env_of(name), name, n_states=60)
    assert report.verdict == "exact", str(report)


def with_element(spec: GroupSpec, element: int, obs=None, action=None, state=None) -> GroupSpec:
    """A two-element copy of a reflection spec with one matrix replaced."""
    matrices = [spec.obs.matrices, spec.action.matrices, spec.state.matrices]
    obs_m, action_m, state_m = ([m[0], m[element]] for m in matrices)
    obs_m[1] = obs_m[1] if obs is None else obs
    action_m[1] = action_m[1] if action is None else action
    state_m[1] = state_m[1] if state is None else state
    return GroupSpec(
        obs_m,
        action_m,
        spec.action_type,
        "wrong",
        state_matrices=state_m,
        simulator=spec.simulator,
        state_angles=spec.state_angles,
    )


def wrong_variants() -> list[tuple[str, GroupSpec]]:
    pendulum, acrobot, idp = get_group("Pendulum-v1"), get_group("Acrobot-v1"), get_group("InvertedDoublePendulum-v5")
    one_sign = np.diag([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, -1.0, -1.0, 1.0])  # forgets to flip the constraint force
    return [
        ("Pendulum-v1", with_element(pendulum, 1, action=np.eye(1))),  # torque not flipped
        ("Acrobot-v1", with_element(acrobot, 1, action=np.eye(3))),  # torques -1 and +1 not swapped
        ("InvertedDoublePendulum-v5", with_element(idp, 1, action=np.eye(1))),
        ("InvertedDoublePendulum-v5", with_element(idp, 1, obs=idp.obs.matrices[1] @ one_sign)),
    ]


@pytest.mark.parametrize("case", range(4))
def test_wrong_reflection_fails(case):
    env_id, spec = wrong_variants()[case]
    report = check_symmetry(env_id, spec, n_states=60)
    assert report.verdict == "broken", str(report)


def test_wrong_reacher_rotation_fails():
    # the fingertip-target vector turned the wrong way: a one-sign slip in the generator
    right = get_group("Reacher-v5/C4")
    generator = right.rotation_generator.copy()
    generator[8, 9], generator[9, 8] = 1.0, -1.0
    angle = np.pi / 2
    state = reacher_group(4).state.matrices[1]
    wrong = GroupSpec.from_generators(
        [rotation_matrix(generator, angle)],
        [np.eye(2)],
        "box",
        "wrong",
        state_generators=[state],
        simulator="mujoco",
        state_angles=(0,),
    )
    report = check_symmetry("Reacher-v5", wrong, n_states=60)
    assert report.verdict == "broken", str(report)
    assert "before stepping" in report.reason  # the observation disagrees with the rotated simulator state


def test_lunar_lander_reports_unchecked():
    for env_id in ("LunarLander-v3", "LunarLanderContinuous-v3"):
        report = check_symmetry(env_id)
        assert report.verdict == "unchecked" and not report.ok
        assert "Box2D" in report.reason and "no simulator state to set" in report.reason
        env = gym.make(env_id)
        get_group(env_id).check_spaces(env.observation_space, env.action_space)
        env.close()


def test_reacher_groups():
    c4, c8 = get_group("Reacher-v5/C4"), get_group("Reacher-v5/C8")
    assert get_group("Reacher-v5") is c4 and (c4.order, c8.order, get_group("Reacher-v4/C8").obs_dim) == (4, 8, 11)
    assert c4.obs.is_signed_permutation() and not c8.obs.is_signed_permutation()
    for k in range(8):  # the element order of from_generators: rotation by k steps of 45 degrees
        np.testing.assert_allclose(c8.rotation(2 * np.pi * k / 8), c8.obs.matrices[k], atol=1e-12)
    np.testing.assert_allclose(c8.rotation(np.pi / 4), c8.obs.matrices[1], atol=1e-12)
    obs = np.array([1.0, 0.5, 0.0, 0.2, 0.1, 0.0, 0.3, 0.4, 0.05, 0.0])  # q0 = 0, target (0.1, 0), tip-target (0.05, 0)
    turned = c8.rotation(np.pi / 2) @ obs
    np.testing.assert_allclose(turned[[0, 2, 4, 5, 8, 9]], [0.0, 1.0, 0.0, 0.1, 0.0, 0.05], atol=1e-12)
    np.testing.assert_array_equal(turned[[1, 3, 6, 7]], obs[[1, 3, 6, 7]])  # elbow and velocities unchanged


def test_rotation_generator_validated():
    a = np.array([[0.0, -1.0], [1.0, 0.0]])
    c4 = GroupSpec.from_generators([np.array([[0.0, -1.0], [1.0, 0.0]])], [np.eye(1)], rotation_generator=a)
    assert c4.order == 4
    with pytest.raises(ValueError, match="skew-symmetric"):
        GroupSpec.from_generators([a], [np.eye(1)], rotation_generator=np.eye(2))
    with pytest.raises(ValueError, match="does not generate"):
        GroupSpec.from_generators([a], [np.eye(1)], rotation_generator=2 * a)
    with pytest.raises(ValueError, match="leave them unchanged"):
        GroupSpec.from_generators([-np.eye(2)], [-np.eye(1)], rotation_generator=a)
    with pytest.raises(ValueError, match="no rotation_generator"):
        get_group("CartPole-v1").rotation(0.1)


def test_simulator_angle_round_trip():
    env = gym.make("Reacher-v5")
    env.reset(seed=0)
    sim = Simulator(env, "mujoco", angles=(0,))
    qpos, qvel = env.unwrapped.data.qpos.copy(), env.unwrapped.data.qvel.copy()
    qpos[0] = 7.0  # a free joint: wound past a full turn
    env.unwrapped.set_state(qpos, qvel)
    state = sim.get_state()
    assert state.shape == (9,) and sim.state_dim == 9
    np.testing.assert_allclose(state[:2], [np.cos(7.0), np.sin(7.0)])
    obs = sim.observe()
    sim.set_state(state)
    np.testing.assert_allclose(sim.observe(), obs, atol=1e-12)  # q0 = 7 - 2 pi: the same observation
    np.testing.assert_allclose(sim.get_state(), state, atol=1e-12)
    env.close()


def env_states(env_id: str, n: int = 128, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Observations of a random walk (with noise, off the visited set) and random actions."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    states, actions = [], []
    for _ in range(n):
        action = env.action_space.sample()
        states.append(obs)
        actions.append(action)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()
    rng = np.random.default_rng(seed)
    noisy = np.array(states, dtype=np.float32) + rng.normal(scale=0.1, size=(n, len(states[0]))).astype(np.float32)
    return noisy, np.array(actions)


MODELS = [
    (PPO, "Acrobot-v1", "Acrobot-v1"),
    (PPO, "LunarLander-v3", "LunarLander-v3"),
    (SAC, "LunarLanderContinuous-v3", "LunarLanderContinuous-v3"),
    (TD3, "Pendulum-v1", "Pendulum-v1"),
    (SAC, "InvertedDoublePendulum-v5", "InvertedDoublePendulum-v5"),
    (SAC, "Reacher-v5", "Reacher-v5/C4"),
    (TQC, "Reacher-v5", "Reacher-v5/C8"),
    (PPO, "Reacher-v4", "Reacher-v4/C8"),
]


@pytest.mark.parametrize("algo, env_id, group", MODELS, ids=[f"{a.__name__}-{g}" for a, _, g in MODELS])
def test_policies_exactly_equivariant(algo, env_id, group, tmp_path):
    th.manual_seed(0)
    kwargs = dict(policy_kwargs=dict(net_arch=[32, 32], group=group), seed=0)
    if algo is PPO:
        kwargs.update(n_steps=64, batch_size=32, n_epochs=2)
    else:
        kwargs.update(learning_starts=50, buffer_size=2_000, batch_size=32)
    model = algo("EquivMlpPolicy", env_id, **kwargs)
    model.learn(200)
    obs, actions = env_states(env_id)
    if algo is not PPO:
        actions = model.policy.scale_action(actions)

    def errors(m) -> list[float]:
        second = value_invariance_error(m, obs) if algo is PPO else q_invariance_error(m, obs, actions)
        return [policy_equivariance_error(m, obs), second]

    assert max(errors(model)) < 1e-6, errors(model)
    model.save(tmp_path / "model")
    loaded = algo.load(tmp_path / "model")
    assert loaded.policy.group_spec.name == get_group(group).name
    assert max(errors(loaded)) < 1e-6
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])


@pytest.mark.parametrize("group, least", [("Reacher-v5/C4", 1e-3), ("Reacher-v5/C8", 1e-5)])
def test_off_grid_error_zero_on_grid_and_not_between(group, least):
    th.manual_seed(0)
    spec = get_group(group)
    model = SAC("EquivMlpPolicy", "Reacher-v5", policy_kwargs=dict(net_arch=[32, 32], group=group), seed=0)
    obs, _ = env_states("Reacher-v5")
    grid = 2 * np.pi * np.arange(spec.order) / spec.order
    on_grid = off_grid_equivariance_error(model, obs, angles=grid)
    between = off_grid_equivariance_error(model, obs)
    # at initialisation C8 is closer to SO(2) than C4: its actions move less between grid angles
    assert on_grid < 1e-6 and between > least and between > 100 * on_grid, (on_grid, between)
    # one cell is every cell: shifting the angles by a grid step leaves the error unchanged
    shifted = off_grid_equivariance_error(model, obs, angles=off_grid_angles(spec.order) + grid[1])
    assert shifted == pytest.approx(between, rel=1e-3)
    # a plain network is as wrong on the grid as between it
    plain = SAC("MlpPolicy", "Reacher-v5", policy_kwargs=dict(net_arch=[32, 32]), seed=0)
    assert off_grid_equivariance_error(plain, obs, angles=grid[1:], group=group) > 1e-3


def test_off_grid_callback_and_errors(tmp_path):
    model = SAC("EquivMlpPolicy", "Reacher-v5", policy_kwargs=dict(net_arch=[16, 16]), learning_starts=50, seed=0)
    callback = EquivarianceCallback(eval_freq=100, off_grid=True, log_path=str(tmp_path / "eq.csv"))
    model.learn(200, callback=callback)
    assert callback.history and all(h["policy_off_grid"] > 1e-4 and h["policy"] < 1e-6 for h in callback.history)
    assert (tmp_path / "eq.csv").read_text().splitlines()[0] == "timestep,policy,q,policy_off_grid"
    cartpole = PPO("EquivMlpPolicy", "CartPole-v1", n_steps=64)
    with pytest.raises(ValueError, match="no rotation_generator"):
        cartpole.learn(64, callback=EquivarianceCallback(eval_freq=64, off_grid=True))
    with pytest.raises(ValueError, match="only defined for rotation groups"):
        off_grid_equivariance_error(cartpole, np.zeros((1, 4)))


def test_compare_group_arms():
    entry = {"policy_kwargs": "dict(net_arch=[64, 64])"}
    changes = arm_changes("EquivMlpPolicy:Reacher-v5/C8", entry, "sac")
    assert changes["policy"] == "'EquivMlpPolicy'"
    assert eval(changes["policy_kwargs"]) == dict(net_arch=[64, 64], group="Reacher-v5/C8")
    assert eval(arm_changes("EquivMlpPolicy:Reacher-v5/C4", {}, "sac")["policy_kwargs"]) == dict(group="Reacher-v5/C4")
    with pytest.raises(UserError, match="no symmetry group is registered for 'Reacher-v5/C5'"):
        arm_changes("EquivMlpPolicy:Reacher-v5/C5", entry, "sac")
    with pytest.raises(ValueError, match="only EquivMlpPolicy and relaxed arms take a group"):
        arm_changes("MlpPolicy:Reacher-v5/C8", entry, "sac")
    with pytest.raises(ValueError, match="unknown arm"):
        arm_changes("Equiv", entry, "sac")

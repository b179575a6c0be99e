"""Tests of ``check_symmetry``: exact, approximate, broken and unchecked symmetries of real environments."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

from sb3_equivariant.groups import GroupSpec, SymmetryReport, check_symmetry
from sb3_equivariant.groups.check import APPROX_RTOL, EXACT_ATOL
from sb3_equivariant.groups.simulator import Simulator

pytestmark = pytest.mark.filterwarnings("ignore:.*InvertedPendulum-v4 is out of date:DeprecationWarning")

I1, I2, I4 = np.eye(1), np.eye(2), np.eye(4)
SWAP = np.array([[0.0, 1.0], [1.0, 0.0]])


def flipped(index: int) -> np.ndarray:
    """The mirror -I4 with the sign of one entry wrong (+1)."""
    diagonal = -np.ones(4)
    diagonal[index] = 1.0
    return np.diag(diagonal)


def cartpole_spec(obs: np.ndarray, state: np.ndarray, action: np.ndarray = SWAP, name: str = "cartpole") -> GroupSpec:
    return GroupSpec(
        [I4, obs], [I2, action], action_type="discrete", name=name, state_matrices=[I4, state], simulator="classic"
    )


def pendulum_spec(obs: np.ndarray, state: np.ndarray, action: np.ndarray = -I1, name: str = "pendulum") -> GroupSpec:
    return GroupSpec([I4, obs], [I1, action], action_type="box", name=name, state_matrices=[I4, state], simulator="mujoco")


def test_cartpole_exact():
    report = check_symmetry("CartPole-v1")
    assert isinstance(report, SymmetryReport)
    assert report.verdict == "exact" and report.ok
    assert report.env_id == "CartPole-v1" and report.spec_name == "CartPole-v1" and report.n_states == 200
    assert report.n_comparisons == 200
    # The dynamics are odd functions computed with exact sign flips: no round-off at all
    assert report.max_abs_gap == 0.0 and report.max_obs_gap == 0.0
    assert report.max_reward_gap == 0.0 and report.termination_mismatches == 0
    assert 0.1 < report.movement < 1.0
    assert report.summary().startswith("exact: next-state gap up to 0.0e+00")
    assert str(report).startswith("check_symmetry(CartPole-v1, group 'CartPole-v1', 200 states): exact")


def test_cartpole_no_step_after_termination_warning():
    # A broken spec terminates some mirrored copies; setting the next state must clear CartPole's termination counter
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        report = check_symmetry("CartPole-v1", cartpole_spec(flipped(3), flipped(3)), n_states=100)
    assert report.termination_mismatches > 0


@pytest.mark.parametrize("env_id", ["InvertedPendulum-v4", "InvertedPendulum-v5"])
def test_inverted_pendulum_approximate(env_id):
    report = check_symmetry(env_id)
    assert report.verdict == "approximate" and report.ok
    # The pole sits 1 mm off the hinge axis; measured 5.5e-3 - 6.2e-3 (0.48% - 0.60% of one step's movement), seeds 0-9
    assert 2e-3 < report.max_abs_gap < 2e-2
    assert 1e-3 < report.relative_gap < APPROX_RTOL / 2
    assert report.max_obs_gap == 0.0  # observation (qpos, qvel) and state agree exactly
    assert report.termination_mismatches == 0 and report.max_reward_gap == 0.0
    assert int(np.argmax(report.gap_per_dim)) == 3  # the hinge's angular velocity drifts most
    summary = report.summary()
    assert summary.startswith(f"approximate: next-state gap up to {report.max_abs_gap:.1e} ({report.relative_gap:.2%}")
    assert "of one step's movement" in summary


def test_inverted_pendulum_other_seeds():
    gaps = [check_symmetry("InvertedPendulum-v5", seed=seed, n_states=50) for seed in (1, 2)]
    assert all(r.verdict == "approximate" and 2e-3 < r.max_abs_gap < 2e-2 for r in gaps)


@pytest.mark.parametrize(
    "env_id, spec, min_relative_gap",
    [
        # One wrong sign, consistent observation and state matrices: only the dynamics reveal it
        ("CartPole-v1", cartpole_spec(flipped(3), flipped(3), name="cartpole-theta-dot"), 1.0),
        ("CartPole-v1", cartpole_spec(flipped(0), flipped(0), name="cartpole-x"), 0.1),
        ("CartPole-v1", cartpole_spec(-I4, -I4, action=I2, name="cartpole-unswapped"), 1.0),
        ("InvertedPendulum-v5", pendulum_spec(-I4, -I4, action=I1, name="pendulum-action"), 1.0),
        ("InvertedPendulum-v5", pendulum_spec(flipped(3), flipped(3), name="pendulum-hinge-velocity"), 1.0),
        ("InvertedPendulum-v5", pendulum_spec(flipped(0), flipped(0), name="pendulum-slider"), 0.1),
        ("InvertedPendulum-v4", pendulum_spec(-I4, -I4, action=I1, name="pendulum-action"), 1.0),
    ],
    ids=lambda p: p.name if isinstance(p, GroupSpec) else None,
)
def test_flipped_sign_broken(env_id, spec, min_relative_gap):
    report = check_symmetry(env_id, spec)
    assert report.verdict == "broken" and not report.ok
    assert report.relative_gap > min_relative_gap
    assert report.max_abs_gap > 0.05
    assert report.max_obs_gap == 0.0
    assert report.summary().startswith("broken: ")
    assert f"'{spec.name}' is not a symmetry of {env_id}" in report.summary()


@pytest.mark.parametrize(
    "env_id, spec",
    [
        ("CartPole-v1", cartpole_spec(flipped(3), -I4, name="cartpole-inconsistent")),
        ("InvertedPendulum-v5", pendulum_spec(flipped(3), -I4, name="pendulum-inconsistent")),
    ],
)
def test_inconsistent_obs_and_state_matrices(env_id, spec):
    report = check_symmetry(env_id, spec, n_states=50)
    assert report.verdict == "broken"
    assert report.max_obs_gap > 0.1
    assert "observation and simulator-state matrices disagree" in report.reason


def test_unchecked_without_simulator_state():
    spec = GroupSpec([I4, -I4], [I2, SWAP], action_type="discrete", name="no-state")
    report = check_symmetry("CartPole-v1", spec)
    assert report.verdict == "unchecked" and not report.ok
    assert "could not be checked" in report.reason and "state_matrices" in report.reason
    assert report.summary().startswith("unchecked: group 'no-state' has no simulator-state matrices")
    assert math.isnan(report.max_abs_gap) and math.isnan(report.relative_gap)
    assert "unchecked" in str(report)


def test_spec_by_name_and_env_instance():
    env = gym.make("CartPole-v1")
    try:
        by_instance = check_symmetry(env, n_states=50)
        by_name = check_symmetry(env, "CartPole-v1", n_states=50)
    finally:
        env.close()
    assert by_instance.verdict == by_name.verdict == "exact"
    assert by_instance.env_id == "CartPole-v1"


def test_deterministic():
    first = check_symmetry("InvertedPendulum-v5", n_states=50, seed=3)
    second = check_symmetry("InvertedPendulum-v5", n_states=50, seed=3)
    other = check_symmetry("InvertedPendulum-v5", n_states=50, seed=4)
    assert first.max_abs_gap == second.max_abs_gap and first.movement == second.movement
    np.testing.assert_array_equal(first.gap_per_dim, second.gap_per_dim)
    assert other.max_abs_gap != first.max_abs_gap


def test_classic_env_with_own_observation_function():
    # Pendulum: state (theta, theta_dot), observation (cos, sin, theta_dot) from _get_obs; mirror theta -> -theta
    mirror = GroupSpec(
        [np.eye(3), np.diag([1.0, -1.0, -1.0])],
        [I1, -I1],
        name="pendulum-mirror",
        state_matrices=[I2, -I2],
        simulator="classic",
    )
    report = check_symmetry("Pendulum-v1", mirror, n_states=100)
    assert report.verdict == "exact", report.summary()
    assert report.max_abs_gap <= EXACT_ATOL and report.max_reward_gap < 1e-10
    wrong = GroupSpec(
        [np.eye(3), np.diag([1.0, -1.0, -1.0])],
        [I1, I1],
        name="pendulum-no-torque-flip",
        state_matrices=[I2, -I2],
        simulator="classic",
    )
    assert check_symmetry("Pendulum-v1", wrong, n_states=100).verdict == "broken"


def test_errors():
    with pytest.raises(ValueError, match="Box actions"):
        check_symmetry("CartPole-v1", "InvertedPendulum-v5")
    state5 = GroupSpec([I4, -I4], [I2, SWAP], "discrete", state_matrices=[np.eye(5), -np.eye(5)], simulator="classic")
    with pytest.raises(ValueError, match="state of CartPole-v1 has 4 entries"):
        check_symmetry("CartPole-v1", state5)
    mujoco_cartpole = GroupSpec([I4, -I4], [I2, SWAP], "discrete", state_matrices=[I4, -I4], simulator="mujoco")
    with pytest.raises(ValueError, match="needs a MuJoCo env"):
        check_symmetry("CartPole-v1", mujoco_cartpole)
    with pytest.raises(
        ValueError, match="check_symmetry needs a symmetry group, and no group is registered for 'MountainCar-v0'"
    ):
        check_symmetry("MountainCar-v0")
    with pytest.raises(ValueError, match="n_states"):
        check_symmetry("CartPole-v1", n_states=0)


def test_simulator_roundtrip():
    env = gym.make("InvertedPendulum-v5")
    try:
        env.reset(seed=0)
        sim = Simulator(env, "mujoco")
        assert sim.state_dim == 4
        state = np.array([0.1, -0.05, 0.3, -0.2])
        sim.set_state(state)
        np.testing.assert_array_equal(sim.get_state(), state)
        np.testing.assert_array_equal(sim.observe(), state)
        with pytest.raises(ValueError, match="shape"):
            sim.set_state(np.zeros(3))
    finally:
        env.close()
    with pytest.raises(ValueError, match="unknown simulator"):
        Simulator(gym.make("CartPole-v1"), "bullet")

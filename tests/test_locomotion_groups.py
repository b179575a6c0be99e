"""The mirror groups of the MuJoCo walkers, derived from their models and verified by stepping mirrored copies."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from sb3_equivariant.groups import GroupSpec, check_symmetry, get_group
from sb3_equivariant.groups.mujoco_mirror import (
    MirrorError,
    MujocoMirror,
    Reflection,
    make_symmetric,
    mirror_asymmetries,
    mirror_group,
)
from sb3_equivariant.groups.registry import WALKER_MIRRORS

STATES = 40
#: Observation rows of each block of the default v5 observations
BLOCKS = {
    "Walker2d-v5": {"qpos": range(0, 8), "qvel": range(8, 17)},
    "Swimmer-v5": {"qpos": range(0, 3), "qvel": range(3, 8)},
    # Ant's cfrc_ext: 6 entries per body from 27 on, the torque (a pseudo-vector) then the force (a vector)
    "Ant-v5": {
        "free position": [0],
        "quaternion": range(1, 5),
        "hinge": range(5, 13),
        "qvel": range(13, 27),
        "torque": [27 + 6 * body + i for body in range(13) for i in range(3)],
        "force": [30 + 6 * body + i for body in range(13) for i in range(3)],
    },
    "Humanoid-v5": {
        "cinert": range(45, 175),
        "cvel": range(175, 253),
        "qfrc_actuator": range(253, 270),
        "cfrc_ext": range(270, 348),
    },
}


@pytest.mark.parametrize("env_id", ["Walker2d-v5", "Swimmer-v5", "Ant-v5"])
def test_derived_mirror_is_exact_and_the_model_has_no_asymmetric_parameter(env_id):
    spec = get_group(env_id)
    assert spec.order == 2 and spec.simulator == "mujoco"
    assert spec.obs.is_signed_permutation() and not np.array_equal(spec.obs.matrices[1], np.eye(spec.obs_dim))
    report = check_symmetry(env_id, n_states=STATES)
    assert report.verdict == "exact", report
    assert mirror_asymmetries(env_id, WALKER_MIRRORS[env_id]) == []


@pytest.mark.parametrize("env_id", ["Humanoid-v5", "HumanoidStandup-v5"])
def test_the_humanoids_are_reported_broken_for_their_own_asymmetries_and_close_when_those_are_removed(env_id):
    asymmetries = mirror_asymmetries(env_id, WALKER_MIRRORS[env_id])
    assert any("right_knee / left_knee stiffness: 0.0 vs 1.0" in a for a in asymmetries), asymmetries
    assert any("right_hip_y / left_hip_y armature" in a for a in asymmetries), asymmetries
    assert check_symmetry(env_id, n_states=STATES).verdict == "broken"
    env = gym.make(env_id)
    assert make_symmetric(env, WALKER_MIRRORS[env_id]) == asymmetries
    assert MujocoMirror(env.unwrapped.model, Reflection(WALKER_MIRRORS[env_id])).asymmetries() == []
    assert env.unwrapped.model.jnt_stiffness[env.unwrapped.model.joint("right_knee").id] == 1.0  # the first takes the second's
    report = check_symmetry(env, get_group(env_id), n_states=STATES)
    assert report.verdict == "approximate", report
    assert report.relative_gap < 0.005


def test_pairing_trusts_geometry_over_names():
    ant = MujocoMirror(gym.make("Ant-v5").unwrapped.model, Reflection((1, -1, 1)))
    names = ant.model.body_names
    pairs = {names[b]: names[p] for b, p in enumerate(ant.body_partner) if names[b]}
    # Ant's legs are named for a body facing y: the one at (+x, +y) mirrors the one at (+x, -y)
    assert pairs["front_left_leg"] == "right_back_leg" and pairs["front_right_leg"] == "back_leg"
    assert pairs["torso"] == "torso"
    walker = MujocoMirror(gym.make("Walker2d-v5").unwrapped.model, Reflection((1, 1, 1)))
    names = walker.model.body_names
    assert {names[b]: names[p] for b, p in enumerate(walker.body_partner)}["thigh"] == "thigh_left"
    # a planar walker: its joints swap with unchanged signs, hips of the ant flip
    assert set(walker.joint_sign) == {1.0}
    hips = [ant.joint_sign[ant.model.joint_names.index(f"hip_{i}")] for i in range(1, 5)]
    assert hips == [-1.0] * 4


def flipped(spec: GroupSpec, kind: str, row: int) -> GroupSpec:
    """The spec with one wrong sign: the mirror's entry of ``row`` (and its transpose, so it stays an involution)."""
    matrices = {
        "obs": spec.obs.matrices[1].copy(),
        "action": spec.action.matrices[1].copy(),
        "state": spec.state.matrices[1].copy(),
    }
    m = matrices[kind]
    column = int(np.flatnonzero(m[row])[0])
    m[row, column] *= -1
    if column != row:
        m[column, row] *= -1
    return GroupSpec(
        [np.eye(len(matrices["obs"])), matrices["obs"]],
        [np.eye(len(matrices["action"])), matrices["action"]],
        state_matrices=[np.eye(len(matrices["state"])), matrices["state"]],
        simulator="mujoco",
        name=f"{spec.name} with row {row} of the {kind} matrix flipped",
    )


def busiest_row(env: gym.Env, rows) -> int:
    """The observation row of a block with the largest mean magnitude along a random walk (a flip there shows)."""
    env.reset(seed=0)
    env.action_space.seed(0)
    observations = []
    for _ in range(200):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        observations.append(obs)
        if terminated or truncated:
            env.reset()
    rows = list(rows)
    return rows[int(np.argmax(np.abs(np.array(observations)[:, rows]).mean(axis=0)))]


CASES = [
    ("Walker2d-v5", "obs", "qpos"),
    ("Walker2d-v5", "obs", "qvel"),
    ("Walker2d-v5", "action", 0),
    ("Walker2d-v5", "state", 3),
    ("Swimmer-v5", "obs", "qpos"),
    ("Swimmer-v5", "action", 1),
    ("Ant-v5", "obs", "free position"),
    ("Ant-v5", "obs", "quaternion"),
    ("Ant-v5", "obs", "hinge"),
    ("Ant-v5", "obs", "qvel"),
    ("Ant-v5", "obs", "torque"),
    ("Ant-v5", "obs", "force"),
    ("Ant-v5", "state", 4),
    ("Humanoid-v5", "obs", "cinert"),
    ("Humanoid-v5", "obs", "cvel"),
    ("Humanoid-v5", "obs", "qfrc_actuator"),
    ("Humanoid-v5", "obs", "cfrc_ext"),
]


@pytest.mark.parametrize("env_id, kind, where", CASES, ids=[f"{e}-{k}-{w}" for e, k, w in CASES])
def test_one_wrong_sign_in_any_block_is_reported_broken(env_id, kind, where):
    spec = get_group(env_id)
    env = gym.make(env_id)
    if env_id.startswith("Humanoid"):
        make_symmetric(env, WALKER_MIRRORS[env_id])  # approximate: a flip must take it to broken
    row = where if isinstance(where, int) else busiest_row(env, BLOCKS[env_id][where])
    report = check_symmetry(env, flipped(spec, kind, row), n_states=STATES)
    assert report.verdict == "broken", report


@pytest.mark.parametrize("env_id", ["Hopper-v5", "HalfCheetah-v5"])
def test_walkers_without_a_mirror_are_refused_naming_why(env_id):
    with pytest.raises(MirrorError, match=r"has no mirror symmetry under the reflection r=.*every body is its own mirror"):
        mirror_group(env_id, (1, -1, 1))
    with pytest.raises(MirrorError, match=r"has no unique mirror image under the reflection r=\[-1.0, 1.0, 1.0\]"):
        mirror_group(env_id, (-1, 1, 1))  # front and back differ


def test_an_env_of_unknown_layout_and_a_bad_reflection_are_refused():
    with pytest.raises(MirrorError, match=r"InvertedPendulumEnv.* has no known observation layout; known: Walker2dEnv"):
        mirror_group("InvertedPendulum-v5", (1, -1, 1))
    with pytest.raises(ValueError, match="three signs"):
        Reflection((1, 0, 1))


def test_observation_options_change_the_derived_blocks():
    spec = mirror_group("Ant-v5", (1, -1, 1), include_cfrc_ext_in_observation=False)
    assert spec.obs_dim == 27
    env = gym.make("Ant-v5", include_cfrc_ext_in_observation=False)
    assert check_symmetry(env, spec, n_states=20).verdict == "exact"


def test_the_walker_groups_are_derived_on_first_use_not_at_import():
    code = (
        "import sys\n"
        "from sb3_equivariant.groups import list_groups\n"
        "assert {'Walker2d-v5', 'Ant-v5', 'Humanoid-v5'} <= set(list_groups())\n"
        "assert 'mujoco' not in sys.modules, 'a MuJoCo model was made at import'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)

"""The groups of gymnasium-robotics' PointMaze and AntMaze tasks, derived from their maps and checked on the simulator."""

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import gymnasium_robotics  # noqa: F401  (registers the mazes)
import numpy as np
import pytest
from stable_baselines3 import SAC, HerReplayBuffer

import sb3_equivariant  # noqa: F401  (registers the policies)
from sb3_equivariant.extras import env_packages
from sb3_equivariant.groups import GroupSpec, check_symmetry, get_group
from sb3_equivariant.groups.maze import PLANE_SYMMETRIES, map_symmetries, maze_group
from sb3_equivariant.metrics import policy_equivariance_error, q_invariance_error
from sb3_equivariant.wrappers import GoalProgress, SuccessInfo

U = [[1, 1, 1, 1, 1], [1, 0, 0, 0, 1], [1, 1, 1, 0, 1], [1, 0, 0, 0, 1], [1, 1, 1, 1, 1]]


def test_the_plane_symmetries_are_the_square_s():
    assert len(PLANE_SYMMETRIES) == 8 and np.array_equal(PLANE_SYMMETRIES[0], np.eye(2))
    keys = {m.astype(int).tobytes() for m in PLANE_SYMMETRIES}
    assert len(keys) == 8 and all(np.allclose(m @ m.T, np.eye(2)) for m in PLANE_SYMMETRIES)


@pytest.mark.parametrize(
    ("maze_map", "found"),
    [
        (U, [np.eye(2), np.diag([1.0, -1.0])]),  # the U opens to the right: only y -> -y
        ([[1, 1, 1, 1], [1, 0, 0, 1], [1, 0, 0, 1], [1, 1, 1, 1]], PLANE_SYMMETRIES),  # a square room: all eight
        ([[1, 1, 1, 1, 1], [1, 0, 0, 0, 1], [1, 0, 0, 0, 1], [1, 1, 1, 1, 1]], None),  # a rectangle: the two mirrors
        ([[1, 1, 1, 1], [1, "r", "g", 1], [1, "g", "g", 1], [1, 1, 1, 1]], [np.eye(2), np.array([[0.0, -1.0], [-1.0, 0.0]])]),
    ],
)
def test_a_map_s_symmetries_keep_every_cell_s_kind(maze_map, found):
    symmetries = map_symmetries(maze_map)
    if found is None:
        found = [np.eye(2), -np.eye(2), np.diag([1.0, -1.0]), np.diag([-1.0, 1.0])]
    assert sorted(m.tobytes() for m in symmetries) == sorted((np.asarray(m, dtype=float) + 0.0).tobytes() for m in found)
    assert np.array_equal(symmetries[0], np.eye(2))


@pytest.mark.parametrize(
    ("env_id", "order"), [("PointMaze_UMaze-v3", 2), ("PointMaze_Open-v3", 4), ("PointMaze_OpenDense-v3", 4)]
)
def test_a_point_maze_has_the_group_of_its_map_and_the_simulator_agrees(env_id, order):
    spec = get_group(env_id)
    assert spec.order == order and spec.keys.names == ["achieved_goal", "desired_goal", "observation"]
    report = check_symmetry(env_id, spec, n_states=60)
    assert report.verdict == "exact", report


def test_a_mirror_the_map_does_not_have_is_found_broken():
    mirror = np.diag([-1.0, 1.0])  # x -> -x: the U's opening would move to the left
    wrong = GroupSpec(
        {"observation": [np.eye(4), np.kron(np.eye(2), mirror)], "achieved_goal": [np.eye(2), mirror]}
        | {"desired_goal": [np.eye(2), mirror]},
        [np.eye(2), mirror],
        name="x-mirror",
        state_matrices=[np.eye(6), np.kron(np.eye(3), mirror)],
        simulator="maze",
    )
    assert check_symmetry("PointMaze_UMaze-v3", wrong, n_states=100).verdict == "broken"


@pytest.mark.parametrize(
    "env_id", ["PointMaze_Medium-v3", "PointMaze_Large_Diverse_GR-v3", "PointMaze_Open_Diverse_G-v3", "AntMaze_Large-v5"]
)
def test_a_maze_without_a_symmetry_says_so(env_id):
    assert maze_group(env_id) is None
    with pytest.raises(KeyError, match="has no reflection or rotation that maps its free, goal and reset cells"):
        get_group(env_id)
    with pytest.raises(ValueError, match="has no reflection or rotation"):
        SAC("EquivMultiInputPolicy", env_id)


def test_sac_with_her_on_a_point_maze_is_exact():
    env = SuccessInfo(gym.make("PointMaze_UMaze-v3", max_episode_steps=50))
    model = SAC(
        "EquivMultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        learning_starts=60,
        policy_kwargs={"net_arch": [16, 16], "group": "PointMaze_UMaze-v3"},
        seed=0,
    )
    model.learn(120)
    space = model.observation_space
    space.seed(0)
    samples = [space.sample() for _ in range(16)]
    obs = {key: np.stack([s[key] for s in samples]) for key in space.spaces}
    assert policy_equivariance_error(model, obs) < 1e-5
    assert q_invariance_error(model, obs, np.random.default_rng(0).uniform(-1, 1, (16, 2))) < 1e-5


def test_success_info_passes_the_maze_s_success_on():
    env = SuccessInfo(gym.make("PointMaze_UMaze-v3"))
    env.reset(seed=0)
    info = env.step(env.action_space.sample())[-1]
    assert info["is_success"] == info["success"]


def test_rl_zoo_imports_gymnasium_robotics_for_its_envs():
    assert env_packages("PointMaze_UMaze-v3") == ["sb3_equivariant", "gymnasium_robotics"]
    assert env_packages("CartPole-v1") == ["sb3_equivariant"]


@pytest.mark.parametrize(("env_id", "order"), [("AntMaze_UMaze-v5", 2), ("AntMaze_Open-v5", 4)])
def test_an_ant_maze_has_the_map_s_mirrors_with_the_ant_s(env_id, order):
    spec, ant = get_group(env_id), get_group("Ant-v5")
    assert spec.order == order and spec.obs_dim == 105 + 4 and spec.action_dim == 8
    y_mirror = next(
        g for g in range(order) if np.allclose(spec.key_representation("desired_goal").matrices[g], np.diag([1, -1]))
    )
    assert np.array_equal(spec.key_representation("observation").matrices[y_mirror], ant.obs.matrices[1])
    assert np.array_equal(spec.action.matrices[y_mirror], ant.action.matrices[1])
    assert check_symmetry(env_id, spec, n_states=40).verdict == "exact"


def test_an_old_ant_maze_is_refused_with_the_version_to_use():
    with pytest.raises(KeyError, match=r"AntMaze groups are for v5, .*use AntMaze_UMaze-v5"):
        get_group("AntMaze_UMaze-v4")


def test_compare_knows_the_mazes_without_importing_gymnasium_robotics_first():
    code = "from sb3_equivariant.experiments.entries import check_env; check_env('PointMaze_UMaze-v3'); print('made')"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and "made" in done.stdout, done.stderr[-2000:]


@pytest.mark.parametrize("command", ["train", "compare"])
def test_a_maze_without_a_symmetry_is_one_line_and_exit_2_before_training(command, tmp_path):
    import yaml

    entry = dict(yaml.safe_load((Path(__file__).parent.parent / "hyperparams" / "sac.yml").read_text())["PointMaze_UMaze-v3"])
    conf = tmp_path / "sac.yml"
    conf.write_text(yaml.safe_dump({"PointMaze_Medium-v3": entry}))
    options = ["-f", str(tmp_path / "zoo")] if command == "train" else ["--seeds", "1", "--out", str(tmp_path / "out")]
    args = [sys.executable, "-m", "sb3_equivariant.cli", command, "--algo", "sac", "--env", "PointMaze_Medium-v3"]
    done = subprocess.run([*args, "-conf", str(conf), *options], capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr[-2000:]
    assert "the map of 'PointMaze_Medium-v3' has no reflection or rotation" in done.stderr
    assert not (tmp_path / "out").exists() and not list((tmp_path / "zoo").rglob("*.zip"))


def test_goal_progress_rewards_the_distance_covered_and_nothing_for_a_fallen_ant():
    env = GoalProgress(gym.make("AntMaze_Open-v5"))
    obs, _ = env.reset(seed=0)
    start = np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])
    rng = np.random.default_rng(0)
    covered = 0.0
    for _ in range(20):
        obs, reward, terminated, _, info = env.step(rng.uniform(-0.3, 0.3, 8))
        assert reward == pytest.approx(info["reward_progress"] + info["reward_survive"] + info["reward_ctrl"])
        assert info["is_success"] == info["success"]
        covered += info["reward_progress"] * env.walker.dt
        assert not terminated
    assert covered == pytest.approx(start - np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"]))
    walker = env.walker
    qpos = walker.data.qpos.copy()
    qpos[2] = 1.5  # the torso above the healthy range, as in Ant-v5
    walker.set_state(qpos, walker.data.qvel.copy())
    _, reward, terminated, _, info = env.step(np.zeros(8))
    assert info["reward_survive"] == 0 and not terminated  # the episode goes on, where SB3's Monitor sees it end
    assert reward == pytest.approx(info["reward_progress"] + info["reward_ctrl"])


def test_goal_progress_is_refused_for_a_maze_without_a_walker():
    with pytest.raises(ValueError, match=r"GoalProgress is for gymnasium-robotics' AntMaze envs.*not PointMaze_UMaze-v3"):
        GoalProgress(gym.make("PointMaze_UMaze-v3"))

"""Groups of Dict observations, EquivMultiInputPolicy for every algorithm, HER, and the goal env's symmetry."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from sb3_contrib import TQC
from stable_baselines3 import A2C, DDPG, DQN, PPO, SAC, TD3, HerReplayBuffer
from stable_baselines3.common.env_util import make_vec_env

import sb3_equivariant  # noqa: F401  (registers the policies, PointGoal-v0 and its group)
from sb3_equivariant.buffers import SymmetricHerReplayBuffer
from sb3_equivariant.callbacks import CumulativeReturnCallback, EquivarianceCallback
from sb3_equivariant.errors import UserError
from sb3_equivariant.experiments.arms import arm_changes
from sb3_equivariant.experiments.report import aggregate
from sb3_equivariant.goal_env import PointGoal
from sb3_equivariant.groups import GroupSpec, check_symmetry, get_group
from sb3_equivariant.metrics import policy_equivariance_error, q_invariance_error, value_invariance_error
from sb3_equivariant.policies.mirror_loss import policy_mirror_loss
from sb3_equivariant.vec_normalize import SymmetricVecNormalize

MIRROR, EXCHANGE = np.diag([-1.0, 1.0]), np.array([[0.0, 1.0], [1.0, 0.0]])
#: the moves +x, -x, +y, -y; the mirror swaps the first two, the exchange x <-> y the x and y moves
MOVES = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


class DiscretePointGoal(gym.ActionWrapper):
    """PointGoal with four moves instead of a force (for DQN)."""

    def __init__(self) -> None:
        super().__init__(PointGoal())
        self.action_space = spaces.Discrete(4)

    def action(self, action):
        return MOVES[int(action)]


def discrete_group() -> GroupSpec:
    keys = {"observation": [np.kron(np.eye(2), MIRROR), np.kron(np.eye(2), EXCHANGE)], "achieved_goal": [MIRROR, EXCHANGE]}
    keys["desired_goal"] = keys["achieved_goal"]
    return GroupSpec.from_generators(keys, [np.eye(4)[[1, 0, 2, 3]], np.eye(4)[[2, 3, 0, 1]]], "discrete", "DiscretePointGoal")


def sampled_obs(space: spaces.Dict, n: int = 24, seed: int = 0) -> dict[str, np.ndarray]:
    space.seed(seed)
    samples = [space.sample() for _ in range(n)]
    return {key: np.stack([s[key] for s in samples]) for key in space.spaces}


# ----------------------------------------------------------------- groups of Dict observations
def test_a_group_acts_key_by_key_in_sorted_order():
    spec = get_group("PointGoal-v0")
    assert spec.order == 8 and spec.keys.names == ["achieved_goal", "desired_goal", "observation"]
    obs = sampled_obs(PointGoal().observation_space)
    for g in range(spec.order):
        moved = spec.transform_obs(g, obs)
        position_matrix = spec.obs.matrices[g][:2, :2]
        assert np.allclose(moved["achieved_goal"], obs["achieved_goal"] @ position_matrix.T)
        assert np.allclose(moved["observation"][:, 2:], obs["observation"][:, 2:] @ position_matrix.T)
        assert moved["desired_goal"].dtype == np.float32
    restored = GroupSpec.from_record(spec.to_record())
    assert restored.same_matrices(spec) and restored.keys.keys == spec.keys.keys
    flat = GroupSpec(spec.obs.matrices, spec.action.matrices, name="flat")
    assert not flat.same_matrices(spec)


def test_goal_keys_must_share_one_representation():
    with pytest.raises(ValueError, match="'achieved_goal' and 'desired_goal' must share one representation"):
        GroupSpec.from_generators(
            {"observation": [np.eye(4)], "achieved_goal": [MIRROR], "desired_goal": [np.eye(2)]}, [MIRROR], name="goals"
        )


def test_matrices_that_mix_keys_are_refused():
    mixing = np.eye(4)[[2, 3, 0, 1]]  # exchanges the two keys of the layout
    with pytest.raises(ValueError, match="mix key 'a' with other keys"):
        GroupSpec([np.eye(4), mixing], [np.eye(1), np.eye(1)], name="mixing", obs_keys=[("a", 2), ("b", 2)])


@pytest.mark.parametrize(
    ("space", "message"),
    [
        (spaces.Box(-1, 1, (8,)), "acts on Dict observations with keys achieved_goal, desired_goal, observation"),
        (
            spaces.Dict({"observation": spaces.Box(-1, 1, (4,)), "goal": spaces.Box(-1, 1, (2,))}),
            "no key achieved_goal, desired_goal in the space; nothing for key goal",
        ),
        (
            spaces.Dict(
                {
                    "observation": spaces.Box(-1, 1, (4,)),
                    "achieved_goal": spaces.Discrete(3),
                    "desired_goal": spaces.Discrete(3),
                }
            ),
            "key 'achieved_goal' is Discrete",
        ),
        (
            spaces.Dict(
                {
                    "observation": spaces.Box(-1, 1, (5,)),
                    "achieved_goal": spaces.Box(-1, 1, (2,)),
                    "desired_goal": spaces.Box(-1, 1, (2,)),
                }
            ),
            "acts on 4 entries of key 'observation', but the space has 5",
        ),
    ],
)
def test_a_dict_group_checks_the_space(space, message):
    with pytest.raises(ValueError, match=message):
        get_group("PointGoal-v0").check_spaces(space, spaces.Box(-1, 1, (2,)))


def test_a_flat_group_refuses_a_dict_space():
    with pytest.raises(ValueError, match=r"acts on flat observations, but the observation space is a Dict .*key by key"):
        get_group("Pendulum-v1").check_spaces(PointGoal().observation_space, spaces.Box(-2, 2, (1,)))


def test_stacking_and_the_gait_clock_are_for_flat_groups():
    spec = get_group("PointGoal-v0")
    with pytest.raises(ValueError, match="a stack of frames is built for flat observations"):
        spec.stacked(2)
    with pytest.raises(ValueError, match="a gait clock is built for flat observations"):
        spec.with_clock()


def test_the_goal_env_has_its_symmetry():
    assert check_symmetry("PointGoal-v0").verdict == "exact"
    wrong = GroupSpec.from_generators(
        {"observation": [np.kron(np.eye(2), MIRROR)], "achieved_goal": [MIRROR], "desired_goal": [MIRROR]},
        [np.eye(2)],  # the force not mirrored
        name="wrong",
        state_generators=[np.kron(np.eye(3), MIRROR)],
        simulator="classic",
    )
    report = check_symmetry("PointGoal-v0", wrong)
    assert report.verdict == "broken" and "of key 'observation'" in report.reason


# ----------------------------------------------------------------- EquivMultiInputPolicy
CONTINUOUS = {
    "PPO": (PPO, {"n_steps": 64, "batch_size": 32}),
    "A2C": (A2C, {"n_steps": 8}),
    "SAC": (SAC, {"learning_starts": 64}),
    "TD3": (TD3, {"learning_starts": 64}),
    "DDPG": (DDPG, {"learning_starts": 64}),
    "TQC": (TQC, {"learning_starts": 64, "policy_kwargs": {"n_quantiles": 5}}),
}


def assert_exact(model, spec, obs, tol=1e-5):
    """Deterministic actions equivariant, and the metrics' errors (values, Q-values) at round-off."""
    actions = model.predict(obs, deterministic=True)[0]
    for g in range(spec.order):
        moved = model.predict(spec.transform_obs(g, obs), deterministic=True)[0]
        expected = spec.transform_action(g, actions)
        assert np.abs(moved - expected).max() <= tol, (g, type(model).__name__)
    assert policy_equivariance_error(model, obs) < tol


@pytest.mark.parametrize("name", list(CONTINUOUS))
def test_equiv_multi_input_policy_is_exact(name, tmp_path):
    cls, options = CONTINUOUS[name]
    kwargs = {**options, "policy_kwargs": {"net_arch": [16, 16], **options.get("policy_kwargs", {})}}
    model = cls("EquivMultiInputPolicy", "PointGoal-v0", seed=0, **kwargs)
    spec = model.policy.group_spec
    obs = sampled_obs(model.observation_space)
    assert_exact(model, spec, obs)
    model.learn(128)
    assert_exact(model, spec, obs)
    if name in ("PPO", "A2C"):
        assert value_invariance_error(model, obs) < 1e-5
    else:
        actions = np.random.default_rng(0).uniform(-1, 1, (len(obs["observation"]), 2)).astype(np.float32)
        assert q_invariance_error(model, obs, actions) < 1e-5
    model.save(tmp_path / "model")
    loaded = cls.load(tmp_path / "model")
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    assert_exact(loaded, loaded.policy.group_spec, obs)


def test_dqn_with_dict_observations_permutes_its_q_values(tmp_path):
    spec = discrete_group()
    env = make_vec_env(DiscretePointGoal, n_envs=1)
    model = DQN("EquivMultiInputPolicy", env, learning_starts=32, policy_kwargs={"group": spec, "net_arch": [16]}, seed=0)
    obs = sampled_obs(model.observation_space)
    model.learn(96)
    with th.no_grad():
        q = model.q_net(model.policy.obs_to_tensor(obs)[0]).numpy()
        for g in range(spec.order):
            q_g = model.q_net(model.policy.obs_to_tensor(spec.transform_obs(g, obs))[0]).numpy()
            assert np.abs(q_g - q @ spec.action.matrices[g].T).max() < 1e-5
    assert policy_equivariance_error(model, obs) < 1e-5
    model.save(tmp_path / "dqn")
    assert policy_equivariance_error(DQN.load(tmp_path / "dqn", env=env), obs) < 1e-5


@pytest.mark.parametrize("strategy", ["future", "final", "episode"])
def test_her_replay_buffer_is_unchanged_with_equivariant_policies(strategy):
    model = SAC(
        "EquivMultiInputPolicy",
        "PointGoal-v0",
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"goal_selection_strategy": strategy},
        learning_starts=60,
        policy_kwargs={"net_arch": [16, 16]},
        seed=0,
    )
    callback = EquivarianceCallback(eval_freq=50)
    model.learn(160, callback=callback)
    assert callback.history and callback.history[-1]["policy"] < 1e-5 and callback.history[-1]["q"] < 1e-5
    assert_exact(model, model.policy.group_spec, sampled_obs(model.observation_space))


def test_plain_multi_input_policy_is_measured_too():
    model = PPO("MultiInputPolicy", "PointGoal-v0", n_steps=64, batch_size=32, seed=0)
    obs = sampled_obs(model.observation_space)
    assert policy_equivariance_error(model, obs, "PointGoal-v0") > 1e-4
    assert value_invariance_error(model, obs, "PointGoal-v0") > 1e-4
    callback = EquivarianceCallback(eval_freq=64, group="PointGoal-v0")
    model.learn(64, callback=callback)
    assert callback.history[-1]["policy"] > 1e-4


def test_the_policy_names_say_which_takes_dict_observations():
    with pytest.raises(
        ValueError, match=r"takes flat Box observations, but the observation space is a Dict .*EquivMultiInputPolicy"
    ):
        SAC("EquivMlpPolicy", "PointGoal-v0")
    with pytest.raises(ValueError, match=r"EquivMultiInputPolicy takes Dict observations, .*use EquivMlpPolicy"):
        PPO("EquivMultiInputPolicy", "Pendulum-v1")


def test_a_group_that_does_not_fit_the_keys_is_refused_before_training():
    with pytest.raises(ValueError, match="acts on flat observations, but the observation space is a Dict"):
        PPO("EquivMultiInputPolicy", "PointGoal-v0", policy_kwargs={"group": "Pendulum-v1"})


def test_symmetric_her_stores_every_episode_with_its_images():
    env = make_vec_env("PointGoal-v0", n_envs=2, seed=0)
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=SymmetricHerReplayBuffer,
        learning_starts=110,
        buffer_size=16_000,
        policy_kwargs={"net_arch": [16]},
        seed=0,
    )
    model.learn(150)
    buffer, spec = model.replay_buffer, get_group("PointGoal-v0")
    assert buffer.n_envs == 2 * spec.order and buffer.buffer_size == 16_000 // (2 * spec.order)
    stored = {key: value[: buffer.pos] for key, value in buffer.observations.items()}
    for g in range(spec.order):
        for env_index in range(2):
            original = {key: value[:, env_index] for key, value in stored.items()}
            image = {key: value[:, g * 2 + env_index] for key, value in stored.items()}
            moved = spec.transform_obs(g, original)
            assert all(np.array_equal(moved[key], image[key]) for key in image)
            expected = spec.transform_action(g, buffer.actions[: buffer.pos, env_index])
            assert np.array_equal(buffer.actions[: buffer.pos, g * 2 + env_index], expected)
    # every image is an episode of its own: HER's episode bookkeeping holds for each column
    assert buffer.pos == 75 and np.all(buffer.ep_length[:50] == 50) and np.all(buffer.ep_length[50:75] == 0)
    batch = buffer.sample(256)
    rewards = PointGoal().compute_reward(batch.next_observations["achieved_goal"], batch.observations["desired_goal"], None)
    assert np.array_equal(batch.rewards.numpy().ravel(), rewards)


def test_symmetric_vec_normalize_keeps_dict_observations_exact(tmp_path):
    env = SymmetricVecNormalize(make_vec_env("PointGoal-v0", n_envs=2, seed=0), norm_obs_keys=["observation", "desired_goal"])
    model = SAC(
        "EquivMultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        learning_starts=110,
        policy_kwargs={"net_arch": [16]},
        seed=0,
    )
    model.learn(150)
    assert sorted(env.obs_rms) == ["desired_goal", "observation"]
    spec, raw = get_group("PointGoal-v0"), sampled_obs(env.observation_space)
    for key, statistics in env.obs_rms.items():
        rep = spec.key_representation(key)
        assert all(np.allclose(m @ statistics.mean, statistics.mean) for m in rep.matrices)
        assert all(np.allclose(np.abs(m) @ statistics.var, statistics.var) for m in rep.matrices)
    normalized = env.normalize_obs(raw)
    assert np.array_equal(normalized["achieved_goal"], raw["achieved_goal"])  # a key left out stays as it is
    assert policy_equivariance_error(model, normalized) < 1e-5
    env.save(tmp_path / "normalize.pkl")
    loaded = SymmetricVecNormalize.load(tmp_path / "normalize.pkl", make_vec_env("PointGoal-v0"))
    assert all(np.array_equal(loaded.normalize_obs(raw)[key], normalized[key]) for key in raw)


# ----------------------------------------------------------------- comparisons on goal tasks
HER_ENTRY = {"policy": "EquivMultiInputPolicy", "replay_buffer_class": "HerReplayBuffer"}


def test_the_arms_of_a_dict_entry_train_the_dict_policies_and_symmetric_her():
    assert arm_changes("EquivMlpPolicy", HER_ENTRY, "sac") == {"policy": "'EquivMultiInputPolicy'"}
    assert arm_changes("MlpPolicy", HER_ENTRY, "tqc") == {"policy": "'MultiInputPolicy'"}
    assert arm_changes("augmented", HER_ENTRY, "sac") == {
        "policy": "'MultiInputPolicy'",
        "replay_buffer_class": "'sb3_equivariant.buffers.SymmetricHerReplayBuffer'",
    }
    with pytest.raises(
        UserError, match="the augmented arm is symmetric HER, for an entry that trains through HerReplayBuffer"
    ):
        arm_changes("augmented", {"policy": "MultiInputPolicy"}, "sac")
    assert arm_changes("mirror-loss", HER_ENTRY, "sac") == {"policy": "'MirrorLossMultiInputPolicy'"}
    with pytest.raises(UserError, match=r"the mirror-loss arm is for .* only, not tqc"):
        arm_changes("mirror-loss", HER_ENTRY, "tqc")
    with pytest.raises(UserError, match="sac has no form of RelaxedEquivMlpPolicy for them"):
        arm_changes("relaxed", HER_ENTRY, "sac")


def goal_result(arm: str, seed: int, successes: list[float]) -> dict:
    return {
        "arm": arm,
        "seed": seed,
        "eval_timesteps": [100 * (i + 1) for i in range(len(successes))],
        "eval_returns": [-10.0] * len(successes),
        "eval_successes": successes,
        "episodes": {"timestep": [50.0], "cumulative_return": [-30.0], "cumulative_success": [0.25]},
        "equivariance": {},
        "wall_time": 1.0,
    }


def test_the_summary_has_a_success_section_for_goal_runs(tmp_path):
    runs = [goal_result("a", seed, [0.2, 0.9, 1.0]) for seed in range(3)]
    runs += [goal_result("b", seed, [0.0, 0.5, 0.9 if seed else 0.8]) for seed in range(3)]
    summary = aggregate(runs, ["a", "b"], tmp_path, title="t", threshold=None, budget=300, failures=[])
    section = summary.split("## Success")[1]
    assert "| a | 1.00 [1.00, 1.00] | 0.25 [0.25, 0.25] | 3/3 | 200 [200, 200] | 200, 200, 200 |" in section
    assert "| b | 0.87 [0.80, 0.90] | 0.25 [0.25, 0.25] | 2/3 | 300 [300, 300] | -, 300, 300 |" in section
    assert "Timesteps to a success rate of 0.9, a / b: **0.67 [" in section
    plain = aggregate([goal_result("a", 0, [1.0])], ["a"], tmp_path, title="t", threshold=None, budget=100, failures=[])
    assert "## Success" in plain
    del runs[0]["eval_successes"]
    assert "## Success" not in aggregate(runs, ["a", "b"], tmp_path, title="t", threshold=None, budget=300, failures=[])


def test_the_cumulative_return_callback_logs_training_success(tmp_path):
    callback = CumulativeReturnCallback(log_path=str(tmp_path / "episodes.csv"))
    model = PPO("MultiInputPolicy", make_vec_env("PointGoal-v0", n_envs=2, seed=0), n_steps=64, batch_size=64, seed=0)
    model.learn(256, callback=callback)
    rows = (tmp_path / "episodes.csv").read_text().splitlines()
    assert rows[0] == "timestep,return,cumulative_return,success,cumulative_success" and len(rows) == 1 + len(callback.returns)
    assert len(callback.successes) == len(callback.returns) == 4  # 2 episodes of 50 steps in each of the 2 envs
    assert float(rows[-1].split(",")[-1]) == pytest.approx(np.mean(callback.successes))


@pytest.mark.parametrize("cls", [PPO, SAC])
def test_the_mirror_loss_takes_dict_observations(cls):
    options = (
        {"n_steps": 64, "batch_size": 32} if cls is PPO else {"learning_starts": 60, "replay_buffer_class": HerReplayBuffer}
    )
    model = cls("MirrorLossMultiInputPolicy", "PointGoal-v0", policy_kwargs={"net_arch": [16]}, seed=0, **options)
    policy = model.policy
    obs, _ = policy.obs_to_tensor(sampled_obs(model.observation_space))
    spec = policy.group_spec
    assert policy_mirror_loss(policy, obs, spec).item() > 1e-6  # plain networks: not equivariant
    model.learn(128)
    assert np.isfinite(policy.last_mirror_loss) and policy.last_mirror_loss > 0
    exact = cls("EquivMultiInputPolicy", "PointGoal-v0", policy_kwargs={"net_arch": [16]}, seed=0, **options)
    assert policy_mirror_loss(exact.policy, obs, spec).item() < 1e-10

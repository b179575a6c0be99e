"""
The two ways out of the symmetric-state trap: a gait clock the mirror shifts by half a period (``GaitClock``,
``GroupSpec.with_clock``), and relaxed equivariance (``RelaxedEquivMlpPolicy``, a residual pathway prior).
"""

import json
import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from policy_checks import assert_actor_critic_exact, predictions
from stable_baselines3 import A2C, PPO, SAC, TD3

import sb3_equivariant  # noqa: F401
from sb3_equivariant.experiments.compare import compare
from sb3_equivariant.groups import GroupSpec, check_symmetry, get_group
from sb3_equivariant.metrics import policy_equivariance_error
from sb3_equivariant.nn import EquivariantMLP, ResidualPathway
from sb3_equivariant.nn.relaxed import plain_representation
from sb3_equivariant.policies.relaxed import RelaxedEquivActorCriticPolicy
from sb3_equivariant.wrappers import GaitClock


def clocked(env_id: str, **kwargs) -> GaitClock:
    return GaitClock(gym.make(env_id), **kwargs)


def symmetric_states(env: gym.Env, n: int, seed: int = 0) -> np.ndarray:
    """Observations of the clocked env whose body part is its own mirror image, at random phases."""
    body = get_group(env.unwrapped.spec.id).obs.matrices[1]
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, body.shape[0]))
    obs = (obs + obs @ body.T) / 2
    phase = rng.uniform(0, 2 * np.pi, size=(n, 1))
    return np.concatenate([obs, np.cos(phase), np.sin(phase)], axis=1).astype(np.float32)


# ---------------------------------------------------------------------------------------------------------- the clock
def test_the_clock_advances_by_its_period_and_starts_at_a_seeded_uniform_phase():
    env = clocked("Walker2d-v5", period=0.4)
    assert env.observation_space.shape == (19,) and env.symmetry_group_name == "Walker2d-v5+clock"
    phases = []
    for seed in range(40):
        obs, _ = env.reset(seed=seed)
        assert np.allclose(obs[-2:], [math.cos(env.phase), math.sin(env.phase)])
        phases.append(env.phase)
    assert env.reset(seed=3)[0][-1] == clocked("Walker2d-v5", period=0.4).reset(seed=3)[0][-1]
    assert len(set(phases)) == 40 and min(phases) >= 0 and max(phases) < 2 * np.pi
    assert np.mean(np.cos(phases)) ** 2 + np.mean(np.sin(phases)) ** 2 < 0.1  # spread over the circle
    start = env.phase
    for _ in range(50):  # 50 steps of dt = 0.008 s: one period of 0.4 s
        obs, *_ = env.step(env.action_space.sample())
    assert math.isclose(env.dt, 0.008) and abs(math.remainder(env.phase - start, 2 * np.pi)) < 1e-9
    # the body's observation is the wrapped env's
    plain = gym.make("Walker2d-v5")
    assert np.array_equal(clocked("Walker2d-v5").reset(seed=5)[0][:-2], plain.reset(seed=5)[0])


def test_bad_clocks_are_refused():
    with pytest.raises(ValueError, match="period must be a positive number of seconds"):
        clocked("Walker2d-v5", period=0)
    with pytest.raises(ValueError, match="already has a GaitClock"):
        GaitClock(clocked("Walker2d-v5"))
    with pytest.raises(ValueError, match=r"has no dt: pass GaitClock\(env, dt="):
        clocked("CartPole-v1")
    assert clocked("CartPole-v1", dt=0.02).symmetry_group_name == "CartPole-v1+clock"
    with pytest.raises(ValueError, match="rotation group: a gait clock is for mirror groups"):
        get_group("Reacher-v5/C4").with_clock()
    with pytest.raises(ValueError, match=r"say which of them shift the gait clock.*with_clock\(shifted="):
        GroupSpec.from_generators([-np.eye(2), np.diag([1.0, -1.0])], [-np.eye(1), np.eye(1)]).with_clock()


def test_with_clock_validates_the_shift_as_any_group():
    """Shifting the clock must be a homomorphism onto the two-element group; for C2 x C2 one element alone is not."""
    group = GroupSpec.from_generators([np.diag([-1.0, 1.0]), np.diag([1.0, -1.0])], [np.eye(1), np.eye(1)])
    assert group.with_clock(shifted=[1, 2]).order == 4  # both mirrors shift, their product keeps
    with pytest.raises(ValueError, match=r"not closed|inconsistent"):
        group.with_clock(shifted=[1])


@pytest.mark.parametrize("env_id", ["Walker2d-v5", "Swimmer-v5", "Ant-v5"])
def test_check_symmetry_is_exact_for_the_clocked_walkers(env_id):
    report = check_symmetry(clocked(env_id), n_states=40)
    assert report.spec_name == f"{env_id}+clock" and report.verdict == "exact", report


def _with_clock_block(spec: GroupSpec, obs_block: np.ndarray, state_block: np.ndarray) -> GroupSpec:
    obs = [m.copy() for m in spec.obs.matrices]
    state = [m.copy() for m in spec.state.matrices]
    obs[1][-2:, -2:], state[1][-2:, -2:] = obs_block, state_block
    return GroupSpec(obs, spec.action.matrices, "box", "hand-made", state_matrices=state, simulator="mujoco")


@pytest.mark.parametrize(
    ("obs_block", "state_block", "message"),
    [
        (np.eye(2), np.eye(2), "no element shifts the gait clock"),  # left unmirrored: a symmetry, but no way out
        (np.eye(2), -np.eye(2), "the observation and simulator-state matrices disagree"),
        (np.diag([-1.0, 1.0]), np.diag([-1.0, 1.0]), "a wrongly signed clock"),  # phi -> pi - phi
        (np.diag([1.0, -1.0]), -np.eye(2), "the observation and simulator-state matrices disagree"),
    ],
)
def test_a_clock_left_unmirrored_or_wrongly_signed_is_broken(obs_block, state_block, message):
    spec = _with_clock_block(get_group("Walker2d-v5+clock"), obs_block, state_block)
    report = check_symmetry(clocked("Walker2d-v5"), spec, n_states=20)
    assert report.verdict == "broken" and message in report.reason, report


def test_the_clocked_policy_is_exact_and_breaks_the_tie_at_a_symmetric_state(tmp_path):
    env = clocked("Walker2d-v5")
    model = PPO("EquivMlpPolicy", env, n_steps=128, batch_size=64, n_epochs=2, seed=0, policy_kwargs=dict(ortho_init=False))
    assert model.policy.group_spec.name == "Walker2d-v5+clock"
    obs = np.random.default_rng(1).normal(size=(32, 19)).astype(np.float32)
    assert_actor_critic_exact(model, obs)
    mirror = get_group("Walker2d-v5").action.matrices[1]
    symmetric = symmetric_states(env, 32)
    actions = model.predict(symmetric, deterministic=True)[0]
    assert np.abs(actions - actions @ mirror.T).max() > 1e-2  # the legs differ at a symmetric body state
    plain_clock = PPO("EquivMlpPolicy", "Walker2d-v5", seed=0, policy_kwargs=dict(ortho_init=False))
    unclocked = plain_clock.predict(symmetric[:, :-2], deterministic=True)[0]
    assert np.abs(unclocked - unclocked @ mirror.T).max() < 1e-5  # without the clock they cannot
    model.learn(256)
    assert_actor_critic_exact(model, obs)
    model.save(tmp_path / "clocked")
    loaded = PPO.load(tmp_path / "clocked", device="cpu")
    assert loaded.policy.group_spec.name == "Walker2d-v5+clock"
    for key, value in predictions(model, obs).items():
        assert np.array_equal(value, predictions(loaded, obs)[key]), key


@pytest.mark.parametrize("algo", [SAC, TD3])
def test_off_policy_clocked_policies_are_exact_after_training_and_reload(algo, tmp_path):
    model = algo(
        "EquivMlpPolicy",
        clocked("Swimmer-v5"),
        learning_starts=64,
        batch_size=32,
        seed=0,
        policy_kwargs=dict(net_arch=[32, 32]),
    )
    assert model.policy.group_spec.name == "Swimmer-v5+clock"
    obs = np.random.default_rng(2).normal(size=(32, 10)).astype(np.float32)
    assert policy_equivariance_error(model, obs) < 1e-6
    model.learn(160)
    assert policy_equivariance_error(model, obs) < 1e-6
    model.save(tmp_path / "clocked")
    loaded = algo.load(tmp_path / "clocked", device="cpu")  # no env: the clocked group comes from the file
    assert loaded.policy.group_spec.name == "Swimmer-v5+clock"
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


def test_every_arm_finds_the_clocked_group_through_the_wrapper():
    """The baselines and symmetric normalisation resolve the clocked group from the env, as the policy does."""
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_equivariant.buffers import SymmetricRolloutBuffer
    from sb3_equivariant.vec_normalize import SymmetricVecNormalize

    venv = SymmetricVecNormalize(make_vec_env(lambda: clocked("Swimmer-v5"), n_envs=2))
    assert venv.group == "Swimmer-v5+clock"
    augmented = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, rollout_buffer_class=SymmetricRolloutBuffer)
    assert augmented.rollout_buffer.group_spec.name == "Swimmer-v5+clock"
    mirror = PPO("MirrorLossMlpPolicy", venv, n_steps=64, batch_size=64)
    assert mirror.policy.group_spec.name == "Swimmer-v5+clock"
    plain = PPO("MlpPolicy", venv, n_steps=64, batch_size=64)
    error = policy_equivariance_error(plain, np.random.default_rng(0).normal(size=(16, 10)))
    assert error > 0  # measured against the clocked group: the obs are 10-dimensional, Swimmer's 8 plus the clock


# ------------------------------------------------------------------------------------------- relaxed equivariance
def test_the_residual_pathway_adds_its_prior_gradient_once():
    rep = plain_representation(3)
    exact = EquivariantMLP(rep, [8], plain_representation(1), th.nn.Tanh, out_channels=4)
    pathway = ResidualPathway(exact, in_features=3, out_features=2, hidden_units=[8], activation_fn=th.nn.Tanh, weight=0.5)
    x = th.randn(16, 3)
    assert th.equal(pathway(x), exact(x))  # the free pathway starts at zero
    with th.no_grad():
        pathway.free.coefficients.normal_()
    out = pathway(x)
    free = pathway.free(x)
    assert th.allclose(out, th.cat([exact(x)[:, :2] + free, exact(x)[:, 2:]], dim=1))
    out.sum().backward()
    got = pathway.free.coefficients.grad.clone()
    pathway.zero_grad()
    free = pathway.free(x)
    (free.sum() + 0.5 * free.pow(2).sum(-1).mean()).backward()
    assert th.allclose(got, pathway.free.coefficients.grad, atol=1e-6)
    assert pathway.last_prior == pytest.approx(float(free.detach().pow(2).sum(-1).mean()), rel=1e-6)
    with pytest.raises(ValueError, match="relaxed_weight must be a finite number >= 0"):
        ResidualPathway(exact, in_features=3, out_features=2, hidden_units=[8], activation_fn=th.nn.Tanh, weight=-1.0)


@pytest.mark.parametrize("algo", [PPO, A2C, SAC, TD3])
def test_relaxed_policies_start_exact_and_leave_exactness_when_trained(algo, tmp_path):
    kwargs = {PPO: dict(n_steps=128, batch_size=64), A2C: dict(n_steps=16)}.get(algo, dict(learning_starts=64, batch_size=64))
    model = algo(
        "RelaxedEquivMlpPolicy",
        "Pendulum-v1",
        seed=0,
        policy_kwargs=dict(net_arch=[32, 32], relaxed_weight=0.01),
        learning_rate=3e-3,
        **kwargs,
    )
    obs = np.random.default_rng(0).normal(size=(64, 3)).astype(np.float32)
    assert policy_equivariance_error(model, obs) < 1e-6
    model.learn(512)
    assert policy_equivariance_error(model, obs) > 1e-4
    pathways = [m for m in model.policy.modules() if isinstance(m, ResidualPathway)]
    assert pathways and all(p.weight == 0.01 for p in pathways)
    model.save(tmp_path / "relaxed")
    loaded = algo.load(tmp_path / "relaxed", device="cpu")
    assert np.array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    assert [m.weight for m in loaded.policy.modules() if isinstance(m, ResidualPathway)] == [p.weight for p in pathways]


def relaxed_pendulum_ppo(**policy_kwargs) -> PPO:
    """A small PPO with ``RelaxedEquivMlpPolicy`` on Pendulum-v1, learning fast enough for the free pathway to move."""
    return PPO(
        "RelaxedEquivMlpPolicy",
        "Pendulum-v1",
        n_steps=128,
        batch_size=64,
        seed=0,
        learning_rate=3e-3,
        policy_kwargs=policy_kwargs,
    )


def test_the_equivariance_callback_logs_the_relaxed_policys_drift(tmp_path):
    from sb3_equivariant.callbacks import EquivarianceCallback

    model = relaxed_pendulum_ppo(relaxed_weight=0.01)
    callback = EquivarianceCallback(eval_freq=128, log_path=str(tmp_path / "equivariance.csv"))
    model.learn(512, callback=callback)
    drift = [row["free_pathway"] for row in callback.history]
    assert drift[0] == 0.0 and drift[-1] > 0.0  # zero before the first update, then the free pathway moves
    assert (tmp_path / "equivariance.csv").read_text().splitlines()[0] == "timestep,policy,value,free_pathway"


def test_the_relaxed_value_stays_exactly_invariant_and_bad_weights_are_refused():
    model = relaxed_pendulum_ppo(relaxed_weight=0.0, relaxed_net_arch=[16])
    assert isinstance(model.policy, RelaxedEquivActorCriticPolicy)
    model.learn(256)
    obs = th.randn(32, 3)
    mirrored = obs @ th.tensor(get_group("Pendulum-v1").obs.matrices[1], dtype=th.float32).T
    with th.no_grad():
        assert th.allclose(model.policy.predict_values(obs), model.policy.predict_values(mirrored), atol=1e-5)
    with pytest.raises(ValueError, match="relaxed_weight must be a finite number >= 0"):
        PPO("RelaxedEquivMlpPolicy", "Pendulum-v1", policy_kwargs=dict(relaxed_weight=float("nan")))


# --------------------------------------------------------------------------------------------- YAML and compare


@pytest.mark.slow
def test_compare_runs_clocked_and_relaxed_arms(tmp_path):
    arms = ["EquivMlpPolicy+clock", "MlpPolicy+clock=0.4", "relaxed=0.5"]
    compare(
        "ppo",
        "Swimmer-v5",
        1,
        256,
        2,
        arms,
        tmp_path,
        eval_freq=128,
        eval_episodes=1,
        hyperparams=["n_steps:128", "batch_size:64", "n_epochs:1"],
    )
    settings = json.loads((tmp_path / "settings.json").read_text())
    assert settings["arms"]["EquivMlpPolicy+clock"]["group"]["name"] == "Swimmer-v5+clock"
    assert settings["arms"]["MlpPolicy+clock=0.4"]["group"] is None
    for arm, policy, obs_dim in (
        ("EquivMlpPolicy+clock", "EquivActorCriticPolicy", 10),
        ("MlpPolicy+clock=0.4", "ActorCriticPolicy", 10),
        ("relaxed=0.5", "RelaxedEquivActorCriticPolicy", 8),
    ):
        model = PPO.load(next((tmp_path / "runs" / arm / "seed0").rglob("Swimmer-v5.zip")), device="cpu")
        assert type(model.policy).__name__ == policy and model.observation_space.shape == (obs_dim,)
    relaxed = PPO.load(next((tmp_path / "runs" / "relaxed=0.5" / "seed0").rglob("Swimmer-v5.zip")), device="cpu")
    assert relaxed.policy.relaxed_weight == 0.5
    assert "EquivMlpPolicy+clock / relaxed=0.5" in (tmp_path / "summary.md").read_text()


@pytest.mark.slow
def test_the_clock_through_a_yaml_env_wrapper_and_the_train_command(tmp_path):
    conf = tmp_path / "clock.yml"
    conf.write_text(
        "Swimmer-v5:\n  policy: 'EquivMlpPolicy'\n  n_timesteps: 128\n  n_steps: 64\n  batch_size: 64\n"
        '  normalize: "dict(norm_obs=True, norm_reward=False, symmetric=True)"\n'
        "  env_wrapper:\n    - sb3_equivariant.wrappers.GaitClock:\n        period: 1.2\n"
    )
    done = subprocess.run(
        [sys.executable, "-m", "sb3_equivariant.cli", "train", "--algo", "ppo", "--env", "Swimmer-v5", "-conf", str(conf),
         "-f", "logs", "--num-threads", "1"],
        cwd=tmp_path, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    model = PPO.load(next((tmp_path / "logs" / "ppo").glob("Swimmer-v5_*/Swimmer-v5.zip")), device="cpu")
    assert model.policy.group_spec.name == "Swimmer-v5+clock" and model.observation_space.shape == (10,)

"""
Learning runs that must reach a return: PPO on CartPole-v1 and SAC on InvertedPendulum-v5 with ``EquivMlpPolicy``.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from cartpole_runs import assert_plays_cartpole, learn_cartpole
from policy_checks import assert_actor_critic_exact
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import EvalCallback, StopTrainingOnRewardThreshold
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

import sb3_equivariant  # noqa: F401

pytestmark = pytest.mark.slow


def test_ppo_equivariant_learns_cartpole_within_30k_steps():
    model, evaluation = learn_cartpole(policy="EquivMlpPolicy")
    # the trained policy really plays well and is still exactly equivariant
    assert_plays_cartpole(model, evaluation, min_return=400)
    obs = np.random.default_rng(0).normal(size=(256, 4)).astype(np.float32)
    assert_actor_critic_exact(model, obs)


def test_sac_equivariant_learns_inverted_pendulum():
    # small networks; the return of the untrained policy is ~20 (seed 0). 500 is half the maximum (1000, the pole held
    # for the whole episode) and 25x the start: only a policy that balances for hundreds of steps gets there.
    th.set_num_threads(1)
    env_id = "InvertedPendulum-v5"
    model = SAC(
        "EquivMlpPolicy", env_id, learning_starts=1000, learning_rate=1e-3, policy_kwargs=dict(net_arch=[64, 64]), seed=0
    )
    eval_env = Monitor(gym.make(env_id))
    eval_env.reset(seed=0)
    start, _ = evaluate_policy(model, eval_env, n_eval_episodes=10)
    assert start < 100
    stop = StopTrainingOnRewardThreshold(reward_threshold=500, verbose=0)
    evaluation = EvalCallback(Monitor(gym.make(env_id)), eval_freq=1000, n_eval_episodes=10, callback_on_new_best=stop)
    model.learn(12_000, callback=evaluation)
    assert evaluation.best_mean_reward >= 500

"""A short PPO training on CartPole-v1 with rl-zoo's hyperparameters, shared by the learning tests."""

import gymnasium as gym
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import EvalCallback, StopTrainingOnRewardThreshold
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

import sb3_equivariant  # noqa: F401


def learn_cartpole(**kwargs) -> tuple[PPO, EvalCallback]:
    """rl-zoo's CartPole-v1 PPO hyperparameters (hyperparams/ppo.yml), fixed seed, stopping at a mean evaluation
    return of 400 or after 30k steps."""
    th.set_num_threads(1)
    model = PPO(
        env=make_vec_env("CartPole-v1", n_envs=8, seed=0),
        n_steps=32,
        batch_size=256,
        gae_lambda=0.8,
        gamma=0.98,
        n_epochs=20,
        ent_coef=0.0,
        learning_rate=lambda p: 1e-3 * p,
        clip_range=lambda p: 0.2 * p,
        seed=0,
        **kwargs,
    )
    stop = StopTrainingOnRewardThreshold(reward_threshold=400, verbose=0)
    evaluation = EvalCallback(Monitor(gym.make("CartPole-v1")), eval_freq=250, n_eval_episodes=10, callback_on_new_best=stop)
    model.learn(30_000, callback=evaluation)
    return model, evaluation


def assert_plays_cartpole(model: PPO, evaluation: EvalCallback, min_return: float) -> None:
    """The run reached 400 within 30k steps, and 10 fresh episodes give a mean return of at least ``min_return``
    (a random policy gets ~22)."""
    assert evaluation.best_mean_reward >= 400 and model.num_timesteps <= 30_000
    eval_env = Monitor(gym.make("CartPole-v1"))
    eval_env.reset(seed=123)
    mean_return, _ = evaluate_policy(model, eval_env, n_eval_episodes=10)
    assert mean_return >= min_return

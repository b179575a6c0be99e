# rl-zoo format, for `sb3-equivariant train --algo trpo --env ENV` and `compare --algo trpo`. rl-zoo's tuned TRPO
# hyperparameters, unchanged except the policy, `normalize` made symmetric (rl_zoo3's VecNormalize breaks equivariance)
# and Pendulum-v1 without gSDE (its state-dependent noise is not equivariant); the plain baseline is the same entry with
# `policy: 'MlpPolicy'`. TRPO's natural-gradient step and line search move the equivariant maps' free coefficients,
# so every policy it tries is exact.
CartPole-v1:
  n_envs: 2
  n_timesteps: !!float 1e5
  policy: 'EquivMlpPolicy'
  n_steps: 512
  batch_size: 512
  cg_damping: !!float 1e-3
  gae_lambda: 0.98
  gamma: 0.99
  learning_rate: !!float 1e-3
  n_critic_updates: 20
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 475

Pendulum-v1:
  n_envs: 2
  n_timesteps: !!float 1e5
  policy: 'EquivMlpPolicy'
  n_steps: 1024
  gamma: 0.9
  n_critic_updates: 15
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: -200

LunarLander-v3:
  n_envs: 2
  n_timesteps: !!float 2e5
  policy: 'EquivMlpPolicy'
  n_steps: 512
  cg_damping: 0.01
  gae_lambda: 0.98
  gamma: 0.99
  learning_rate: !!float 1e-3
  n_critic_updates: 15
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 10000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 200

Acrobot-v1:
  normalize: "dict(norm_obs=True, norm_reward=True, symmetric=True)"
  n_envs: 2
  n_timesteps: !!float 1e5
  policy: 'EquivMlpPolicy'
  n_steps: 1024
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: -100

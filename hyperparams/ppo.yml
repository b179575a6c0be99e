# rl-zoo format, for `python -m rl_zoo3.train --algo ppo --env ENV --gym-packages sb3_equivariant -conf hyperparams/ppo.yml`
# or `sb3-equivariant train --algo ppo --env ENV`. The plain baseline is the same entry with `policy: 'MlpPolicy'`
# (e.g. `--hyperparams policy:"'MlpPolicy'"`). No `normalize`: rl_zoo3's VecNormalize breaks equivariance.
# CartPole-v1: rl-zoo's tuned PPO hyperparameters, unchanged except the policy.
CartPole-v1:
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: 'EquivMlpPolicy'
  n_steps: 32
  batch_size: 256
  gae_lambda: 0.8
  gamma: 0.98
  n_epochs: 20
  ent_coef: 0.0
  learning_rate: lin_0.001
  clip_range: lin_0.2
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 475

InvertedPendulum-v4:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'EquivMlpPolicy'
  n_steps: 256
  batch_size: 64
  gae_lambda: 0.95
  gamma: 0.99
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: !!float 3e-4
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=[64, 64])"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 950

InvertedPendulum-v5:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'EquivMlpPolicy'
  n_steps: 256
  batch_size: 64
  gae_lambda: 0.95
  gamma: 0.99
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: !!float 3e-4
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=[64, 64])"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 950

# Acrobot-v1 and LunarLander-v3: rl-zoo's PPO settings without normalisation, shorter budgets
Acrobot-v1:
  n_envs: 16
  n_timesteps: !!float 2e5
  n_steps: 256
  gae_lambda: 0.94
  gamma: 0.99
  n_epochs: 4
  ent_coef: 0.0
  policy: 'EquivMlpPolicy'
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 10000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: -100

LunarLander-v3:
  n_envs: 16
  n_timesteps: !!float 1e6
  n_steps: 1024
  batch_size: 64
  gae_lambda: 0.98
  gamma: 0.999
  n_epochs: 4
  ent_coef: 0.01
  policy: 'EquivMlpPolicy'
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 20000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 200

# Reacher and InvertedDoublePendulum: the InvertedPendulum settings with longer budgets
Reacher-v5:
  n_envs: 4
  n_timesteps: !!float 3e5
  n_steps: 512
  batch_size: 64
  gae_lambda: 0.95
  gamma: 0.99
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: !!float 3e-4
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=[64, 64])"
  policy: 'EquivMlpPolicy'
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 10000
        off_grid: true  # the policy's error between the C_N grid angles
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: -5

InvertedDoublePendulum-v5:
  n_envs: 4
  n_timesteps: !!float 3e5
  n_steps: 512
  batch_size: 64
  gae_lambda: 0.95
  gamma: 0.99
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: !!float 3e-4
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=[64, 64])"
  policy: 'EquivMlpPolicy'
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 10000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 9000

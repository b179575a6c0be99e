# rl-zoo format. The plain baseline uses the same entries with `policy: 'MlpPolicy'`.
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

# rl-zoo format, for `sb3-equivariant train --algo dqn --env ENV` and `compare --algo dqn`. rl-zoo's tuned DQN
# hyperparameters (CartPole-v1, LunarLander-v3, Acrobot-v1), unchanged except the policy; the plain baseline is the
# same entry with `policy: 'MlpPolicy'`. The Q-values of the equivariant policy are permuted with the actions.
CartPole-v1:
  n_timesteps: !!float 5e4
  policy: 'EquivMlpPolicy'
  learning_rate: !!float 2.3e-3
  batch_size: 64
  buffer_size: 100000
  learning_starts: 1000
  gamma: 0.99
  target_update_interval: 10
  train_freq: 256
  gradient_steps: 128
  exploration_fraction: 0.16
  exploration_final_eps: 0.04
  policy_kwargs: "dict(net_arch=[256, 256])"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 475

LunarLander-v3:
  n_timesteps: !!float 1e5
  policy: 'EquivMlpPolicy'
  learning_rate: !!float 6.3e-4
  batch_size: 128
  buffer_size: 50000
  learning_starts: 0
  gamma: 0.99
  target_update_interval: 250
  train_freq: 4
  gradient_steps: -1
  exploration_fraction: 0.12
  exploration_final_eps: 0.1
  policy_kwargs: "dict(net_arch=[256, 256])"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 10000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 200

Acrobot-v1:
  n_timesteps: !!float 1e5
  policy: 'EquivMlpPolicy'
  learning_rate: !!float 6.3e-4
  batch_size: 128
  buffer_size: 50000
  learning_starts: 0
  gamma: 0.99
  target_update_interval: 250
  train_freq: 4
  gradient_steps: -1
  exploration_fraction: 0.12
  exploration_final_eps: 0.1
  policy_kwargs: "dict(net_arch=[256, 256])"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 10000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: -100

# MiniGrid-DoorKey-5x5-v0 (the minigrid extra): the 7 x 7 view alone (ImgObsWrapper), unscaled (normalize_images=False:
# its pixels are indices 0 to 10), MiniGrid's small CNN (EquivCnnPolicy; the plain baseline is CnnPolicy with the same
# CNN, compare's MlpPolicy arm). rl-zoo has no DQN entry for MiniGrid: Atari's DQN settings, scaled to 300,000 steps
# (exploration over the first 20%, a target update every 1,000 steps). In pilots of the plain CNN, 100,000 steps gave
# no evaluation return above 0.08 (2 seeds); in 300,000 the greedy policy reached 0.58 at 45,000 steps, lost it, and
# came back to 0.8 at 255,000 (1 seed).
MiniGrid-DoorKey-5x5-v0:
  env_wrapper: minigrid.wrappers.ImgObsWrapper
  n_envs: 1
  n_timesteps: !!float 3e5
  policy: 'EquivCnnPolicy'
  learning_rate: !!float 1e-4
  batch_size: 32
  buffer_size: 100000
  learning_starts: 1000
  gamma: 0.99
  target_update_interval: 1000
  train_freq: 4
  gradient_steps: 1
  exploration_fraction: 0.2
  exploration_final_eps: 0.01
  policy_kwargs: "dict(normalize_images=False)"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 10000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 0.9

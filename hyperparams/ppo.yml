# rl-zoo format, for `sb3-equivariant train --algo ppo --env ENV` (rl_zoo3's train, which also reads the package's
# keys: symmetric `normalize`, `rollout_buffer_class`). The plain baseline is the same entry with `policy: 'MlpPolicy'`
# (e.g. `--hyperparams policy:"'MlpPolicy'"`). Plain `normalize` (rl_zoo3's VecNormalize) breaks equivariance;
# `symmetric=True` in its settings (or `normalize: symmetric`) makes it SymmetricVecNormalize.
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

# The MuJoCo walkers: PPO's settings for MuJoCo (Schulman et al. 2017, SB3's defaults: 2048 steps, minibatches of
# 64, 10 epochs, learning rate 3e-4), 64 x 64 units for each network, observations and rewards normalised with
# SymmetricVecNormalize (the same for every arm of a comparison). Thresholds, fixed before any run: 1000 on
# Walker2d-v5 and Ant-v5 is the return of staying healthy for the whole 1000-step episode without moving (the
# healthy reward is 1 per step), so reaching it means the agent keeps its body up and does not lose what it gains
# in control costs; on Swimmer-v5 (no healthy reward) 100 is a swimmer moving forward at 0.1 m/s on average.
Walker2d-v5:
  n_envs: 1
  n_timesteps: !!float 1e6
  policy: 'EquivMlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True, symmetric=True)"
  n_steps: 2048
  batch_size: 64
  gae_lambda: 0.95
  gamma: 0.99
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: !!float 3e-4
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]))"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 10000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 1000

Ant-v5:
  n_envs: 1
  n_timesteps: !!float 1e6
  policy: 'EquivMlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True, symmetric=True)"
  n_steps: 2048
  batch_size: 64
  gae_lambda: 0.95
  gamma: 0.99
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: !!float 3e-4
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]))"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 10000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 1000

Swimmer-v5:
  n_envs: 1
  n_timesteps: !!float 1e6
  policy: 'EquivMlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True, symmetric=True)"
  n_steps: 2048
  batch_size: 64
  gae_lambda: 0.95
  gamma: 0.9999
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: !!float 3e-4
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]))"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 10000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 100

# AntMaze_Open-v5 (gymnasium-robotics: an Ant reaching goals drawn in an open 3 x 5 arena, 700 steps): the Ant-v5
# entry's PPO settings, with GoalProgress's dense reward (the goal distance's decrease per second, the Ant's healthy
# reward, none once it has fallen over, and its control cost), which the arena's mirrors and half turn keep; the
# recorded returns are the maze's own (steps at the goal), the success is the Ant within 0.45 of the goal at the end
AntMaze_Open-v5:
  n_envs: 1
  n_timesteps: !!float 2e6
  policy: 'EquivMultiInputPolicy'
  env_wrapper: sb3_equivariant.wrappers.GoalProgress
  normalize: "dict(norm_obs=True, norm_reward=True, symmetric=True)"
  n_steps: 2048
  batch_size: 64
  gae_lambda: 0.95
  gamma: 0.99
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: !!float 3e-4
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]))"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 50000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 100

# MiniGrid (the minigrid extra): the agent's 7 x 7 egocentric view alone (ImgObsWrapper), the mirror of the view with
# turn-left and turn-right exchanged, EquivCnnPolicy with MiniGrid's small CNN (three 2 x 2 convolutions, 128
# features); rl-zoo's MiniGrid settings (after rl-starter-files) otherwise. The view's pixels are object, colour and
# state indices (0 to 10), so they are not scaled by 1/255 (normalize_images=False): scaled, a pilot of the plain CNN
# did not learn DoorKey-5x5 in 100,000 steps; unscaled, it did in 40,000. An entropy bonus of 0.01 in place of rl-zoo's
# 0.0: without it, 3 of 10 runs of the plain CNN never scored on DoorKey-5x5 in 100,000 steps, with it none. The plain
# baseline is `policy: 'CnnPolicy'` with the same CNN unequivariant (features_extractor_class=EquivCnnExtractor without
# a group) and the same 64 x 64 layers after it, which compare's MlpPolicy arm trains.
MiniGrid-DoorKey-5x5-v0: &minigrid-cnn
  env_wrapper: minigrid.wrappers.ImgObsWrapper
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: 'EquivCnnPolicy'
  n_steps: 128
  batch_size: 64
  gae_lambda: 0.95
  gamma: 0.99
  n_epochs: 10
  ent_coef: 0.01
  learning_rate: !!float 2.5e-4
  clip_range: 0.2
  policy_kwargs: "dict(normalize_images=False)"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 10000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 0.9

MiniGrid-LavaGapS7-v0:
  <<: *minigrid-cnn
  n_timesteps: !!float 2e5

MiniGrid-KeyCorridorS3R1-v0:
  <<: *minigrid-cnn
  n_timesteps: !!float 1e5

MiniGrid-DoorKey-6x6-v0:
  <<: *minigrid-cnn
  n_timesteps: !!float 3e5

MiniGrid-DoorKey-8x8-v0:
  <<: *minigrid-cnn
  n_timesteps: !!float 1e6

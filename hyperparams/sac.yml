# rl-zoo format, for `python -m rl_zoo3.train --algo sac --env ENV --gym-packages sb3_equivariant -conf hyperparams/sac.yml`
# or `sb3-equivariant train --algo sac --env ENV`. The plain baseline is the same entry with `policy: 'MlpPolicy'`
# (e.g. `--hyperparams policy:"'MlpPolicy'"`). No `normalize`: rl_zoo3's VecNormalize breaks equivariance.
# Small networks (64, 64) so that a run takes minutes on 2 cores.
InvertedPendulum-v4:
  n_timesteps: !!float 3e4
  policy: 'EquivMlpPolicy'
  learning_starts: 1000
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=[64, 64])"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 2000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 950

InvertedPendulum-v5:
  n_timesteps: !!float 3e4
  policy: 'EquivMlpPolicy'
  learning_starts: 1000
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=[64, 64])"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 2000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 950

# Pendulum-v1: rl-zoo's discount (0.98), small networks
Pendulum-v1:
  n_timesteps: !!float 2e4
  policy: 'EquivMlpPolicy'
  learning_starts: 1000
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=[64, 64])"
  gamma: 0.98
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 2000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: -200

# Reacher: the group is C4 by default; `policy_kwargs` group='Reacher-v5/SO2' (exact at every angle, the best
# arm in the SAC results of docs/measured/sample-efficiency.md), '/O2', '/C8' or '/C2' picks another
Reacher-v4:
  n_timesteps: !!float 3e4
  policy: 'EquivMlpPolicy'
  learning_starts: 1000
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=[64, 64])"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 2000
        off_grid: true  # the policy's error between the C_N grid angles
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: -5

Reacher-v5:
  n_timesteps: !!float 3e4
  policy: 'EquivMlpPolicy'
  learning_starts: 1000
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=[64, 64])"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 2000
        off_grid: true  # the policy's error between the C_N grid angles
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: -5

InvertedDoublePendulum-v4:
  n_timesteps: !!float 1e5
  policy: 'EquivMlpPolicy'
  learning_starts: 1000
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=[64, 64])"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 9000

InvertedDoublePendulum-v5:
  n_timesteps: !!float 1e5
  policy: 'EquivMlpPolicy'
  learning_starts: 1000
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=[64, 64])"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 9000

# LunarLanderContinuous-v3: rl-zoo's SAC settings (tau 0.01, 10k random steps), small networks
LunarLanderContinuous-v3:
  n_timesteps: !!float 3e5
  policy: 'EquivMlpPolicy'
  learning_starts: 10000
  learning_rate: !!float 7.3e-4
  policy_kwargs: "dict(net_arch=[64, 64])"
  batch_size: 256
  tau: 0.01
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 10000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 200

# PointGoal-v0 (the package's goal task, Dict observations): SAC + HER as rl-zoo's FetchReach-v1 entry (future goals,
# 4 per transition, gamma 0.95), small networks. The arms' policies are the Dict ones (EquivMultiInputPolicy,
# MultiInputPolicy), and `augmented` is symmetric HER (SymmetricHerReplayBuffer)
PointGoal-v0:
  n_timesteps: !!float 1e4
  policy: 'EquivMultiInputPolicy'
  buffer_size: 1000000
  batch_size: 256
  gamma: 0.95
  learning_rate: !!float 1e-3
  learning_starts: 500
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4)"
  policy_kwargs: "dict(net_arch=[64, 64])"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 1000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: -10

# PointMaze_UMaze-v3 (gymnasium-robotics, sparse reward, 300 steps): SAC + HER as rl-zoo's FetchReach-v1 entry (future
# goals, 4 per transition), 64 x 64 networks, but discount 0.99: the way round the U's wall takes some 100 steps, and
# with Fetch's 0.95 no run learned it; SuccessInfo passes the maze's `success` on as `is_success`, which SB3's
# evaluation reads (the success rates of the summary)
PointMaze_UMaze-v3:
  n_timesteps: !!float 1e5
  policy: 'EquivMultiInputPolicy'
  env_wrapper: sb3_equivariant.wrappers.SuccessInfo
  buffer_size: 1000000
  batch_size: 256
  gamma: 0.99
  learning_rate: !!float 1e-3
  learning_starts: 1000
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4)"
  policy_kwargs: "dict(net_arch=[64, 64])"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 0.5

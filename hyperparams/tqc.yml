# rl-zoo format, for `python -m rl_zoo3.train --algo tqc --env ENV --gym-packages sb3_equivariant -conf hyperparams/tqc.yml`
# or `sb3-equivariant train --algo tqc --env ENV`. The plain baseline is the same entry with `policy: 'MlpPolicy'`
# (e.g. `--hyperparams policy:"'MlpPolicy'"`). No `normalize`: rl_zoo3's VecNormalize breaks equivariance.
# Small networks (64, 64) so that a run takes minutes on 2 cores.
InvertedPendulum-v4:
  n_timesteps: !!float 3e4
  policy: 'EquivMlpPolicy'
  learning_starts: 1000
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=[64, 64])"
  top_quantiles_to_drop_per_net: 2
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
  top_quantiles_to_drop_per_net: 2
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
  top_quantiles_to_drop_per_net: 2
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
  top_quantiles_to_drop_per_net: 2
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
  top_quantiles_to_drop_per_net: 2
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
  top_quantiles_to_drop_per_net: 2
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
  top_quantiles_to_drop_per_net: 2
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
  top_quantiles_to_drop_per_net: 2
  batch_size: 256
  tau: 0.01
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 10000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 200

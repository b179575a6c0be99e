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


# rl-zoo format, for `sb3-equivariant train --algo ars --env ENV` and `compare --algo ars`. rl-zoo's tuned ARS
# hyperparameters, unchanged except the policy and `normalize` made symmetric (rl_zoo3's VecNormalize breaks
# equivariance). CartPole-v1's LinearPolicy is written as the MLP policy without hidden layers or bias (the same linear
# map), so that the `EquivMlpPolicy` and `MlpPolicy` arms of a comparison are both linear; `EquivLinearPolicy` is
# that policy too. ARS perturbs the equivariant maps' free coefficients, so every candidate it evaluates is exact.
# ARS keeps no buffer: a comparison has no `augmented` arm.
CartPole-v1:
  n_envs: 1
  n_timesteps: !!float 5e4
  policy: 'EquivMlpPolicy'
  n_delta: 2
  policy_kwargs: "dict(net_arch=[], with_bias=False)"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 475

Pendulum-v1:
  n_envs: 1
  n_timesteps: !!float 2e6
  policy: 'EquivMlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=False, symmetric=True)"
  learning_rate: !!float 0.018
  n_delta: 4
  n_top: 1
  delta_std: 0.1
  policy_kwargs: "dict(net_arch=[16])"
  zero_policy: False
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 50000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: -200

Acrobot-v1:
  n_envs: 1
  n_timesteps: !!float 5e5
  policy: 'EquivMlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=False, symmetric=True)"
  learning_rate: !!float 0.018
  n_delta: 4
  n_top: 1
  delta_std: 0.1
  policy_kwargs: "dict(net_arch=[16])"
  zero_policy: False
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 25000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: -100

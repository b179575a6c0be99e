# rl-zoo format, for `python -m rl_zoo3.train --algo a2c --env ENV --gym-packages sb3_equivariant -conf hyperparams/a2c.yml`
# or `sb3-equivariant train --algo a2c --env ENV`. The plain baseline is the same entry with `policy: 'MlpPolicy'`
# (e.g. `--hyperparams policy:"'MlpPolicy'"`). No `normalize`: rl_zoo3's VecNormalize breaks equivariance.
# CartPole-v1: rl-zoo's A2C entry (8 envs, no entropy bonus) with a shorter budget.
CartPole-v1:
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: 'EquivMlpPolicy'
  ent_coef: 0.0
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 475

InvertedPendulum-v4:
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: 'EquivMlpPolicy'
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=[64, 64])"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 950

InvertedPendulum-v5:
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: 'EquivMlpPolicy'
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=[64, 64])"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 950

# Acrobot-v1 and LunarLander-v3: rl-zoo's A2C settings without normalisation
Acrobot-v1:
  n_envs: 16
  n_timesteps: !!float 5e5
  ent_coef: 0.0
  policy: 'EquivMlpPolicy'
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 10000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: -100

LunarLander-v3:
  n_envs: 8
  n_timesteps: !!float 1e6
  gamma: 0.995
  n_steps: 5
  learning_rate: lin_0.00083
  ent_coef: 0.00001
  policy: 'EquivMlpPolicy'
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 20000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 200

# rl-zoo format, for `python -m rl_zoo3.train --algo crossq --env ENV --gym-packages sb3_equivariant -conf hyperparams/crossq.yml`
# or `sb3-equivariant train --algo crossq --env ENV`. The plain baseline is the same entry with `policy: 'MlpPolicy'`
# (e.g. `--hyperparams policy:"'MlpPolicy'"`). No `normalize`: rl_zoo3's VecNormalize breaks equivariance (CrossQ's
# batch renormalisation, kept symmetric by EquivMlpPolicy, normalises inside the networks anyway).
# rl-zoo's CrossQ settings (policy_delay, Pendulum-v1's and the MuJoCo envs' entries) with small networks, (64, 64) for
# the actor and (256, 256) for the critics (CrossQ's critics are wide: 1024 units by default), so that a run takes
# minutes on 2 cores.
InvertedPendulum-v4:
  n_timesteps: !!float 2e4
  policy: 'EquivMlpPolicy'
  learning_starts: 1000
  learning_rate: !!float 1e-3
  policy_delay: 3
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], qf=[256, 256]))"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 2000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 950

InvertedPendulum-v5:
  n_timesteps: !!float 2e4
  policy: 'EquivMlpPolicy'
  learning_starts: 1000
  learning_rate: !!float 1e-3
  policy_delay: 3
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], qf=[256, 256]))"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 2000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 950

# Pendulum-v1: rl-zoo's CrossQ entry (20k steps, policy_delay 2), small networks
Pendulum-v1:
  n_timesteps: !!float 2e4
  policy: 'EquivMlpPolicy'
  learning_starts: 1000
  policy_delay: 2
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], qf=[256, 256]))"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 2000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: -200

InvertedDoublePendulum-v5:
  n_timesteps: !!float 1e5
  policy: 'EquivMlpPolicy'
  learning_starts: 1000
  learning_rate: !!float 1e-3
  policy_delay: 3
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], qf=[256, 256]))"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 9000

# Reacher: C4, a finite group (CrossQ's EquivMlpPolicy refuses the rotation groups '/SO2' and '/O2')
Reacher-v5:
  n_timesteps: !!float 3e4
  policy: 'EquivMlpPolicy'
  learning_starts: 1000
  learning_rate: !!float 1e-3
  policy_delay: 3
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], qf=[256, 256]))"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 2000
        off_grid: true  # the policy's error between the C_N grid angles
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: -5

# rl-zoo format, for `sb3-equivariant train --algo ppo_mask --env ENV` and `compare --algo ppo_mask` (sb3-contrib's
# MaskablePPO, which rl_zoo3 does not list: the package adds it as ppo_mask). MirrorMaze-v0 is the package's maze
# with action masks (sb3_equivariant.envs): its moves into walls are masked, and its group, the mirror about the
# middle column, permutes the masks with the actions. The plain baseline is the same entry with `policy: 'MlpPolicy'`.
# Sized for 2 CPU cores (a run takes minutes).
MirrorMaze-v0:
  n_envs: 4
  n_timesteps: !!float 5e4
  policy: 'EquivMlpPolicy'
  n_steps: 128
  batch_size: 128
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.01
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=[64, 64])"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 0.8

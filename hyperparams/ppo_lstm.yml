# rl-zoo format, for `sb3-equivariant train --algo ppo_lstm --env ENV` and `compare --algo ppo_lstm` (sb3-contrib's
# RecurrentPPO on rl_zoo3's velocity-masked envs). rl-zoo's tuned entries, with the policy EquivMlpLstmPolicy (the
# plain baseline is the same entry with `policy: 'MlpLstmPolicy'`), symmetric normalisation (rl_zoo3's VecNormalize
# breaks equivariance) and, for PendulumNoVel-v1, no gSDE: its state-dependent noise matrix is not equivariant, so
# this entry samples independent Gaussian noise for every arm.
CartPoleNoVel-v1:
  normalize: "dict(norm_obs=True, norm_reward=True, symmetric=True)"
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: 'EquivMlpLstmPolicy'
  n_steps: 32
  batch_size: 256
  gae_lambda: 0.8
  gamma: 0.98
  n_epochs: 20
  ent_coef: 0.0
  learning_rate: lin_0.001
  clip_range: lin_0.2
  policy_kwargs: "dict(
                    ortho_init=False,
                    activation_fn=nn.ReLU,
                    lstm_hidden_size=64,
                    enable_critic_lstm=True,
                    net_arch=dict(pi=[64], vf=[64])
                  )"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: 475

PendulumNoVel-v1:
  normalize: "dict(norm_obs=True, norm_reward=True, symmetric=True)"
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'EquivMlpLstmPolicy'
  n_steps: 1024
  gae_lambda: 0.95
  gamma: 0.9
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: !!float 1e-3
  clip_range: 0.2
  policy_kwargs: "dict(
                    ortho_init=False,
                    activation_fn=nn.ReLU,
                    lstm_hidden_size=64,
                    enable_critic_lstm=True,
                    net_arch=dict(pi=[64], vf=[64])
                  )"
  callback:
    - sb3_equivariant.callbacks.EquivarianceCallback:
        eval_freq: 5000
    - sb3_equivariant.callbacks.CumulativeReturnCallback:
        threshold: -200

# Decision Transformer settings per env for `sb3-equivariant collect` (the `collect:` block) and
# `sb3-equivariant dt-train` (the rest; defaults after the original DT in sb3_equivariant/offline/config.py).
# Sized for 2 CPU cores: hidden 64 (not the original 128, 4x the compute), batch 32, a higher learning rate with a
# short warm-up, so that a run takes minutes.
InvertedPendulum-v5:
  hidden: 64
  batch_size: 32
  learning_rate: !!float 3e-4
  warmup_steps: 500
  eval_freq: 250
  eval_episodes: 10
  collect:
    threshold: 950            # the expert trains until a 10-episode deterministic evaluation reaches this
    expert_timesteps: 100000  # budget for that
    medium_timesteps: 20000   # the medium agent stops here
  return_scale: 1000.0
  target_return: 1000.0
  max_episode_steps: 1000
  threshold: 950

CartPole-v1:
  hidden: 64
  batch_size: 32
  learning_rate: !!float 3e-4
  warmup_steps: 500
  eval_freq: 100
  eval_episodes: 10
  collect:
    threshold: 475
    expert_timesteps: 100000
    medium_timesteps: 10000
  return_scale: 500.0
  target_return: 500.0
  max_episode_steps: 500
  threshold: 475

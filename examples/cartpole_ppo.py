"""
PPO on CartPole-v1, ``EquivMlpPolicy`` against ``MlpPolicy``, 3 seeds each, with the hyperparameters of
``hyperparams/ppo.yml``. Prints, per seed, the timestep at which the mean of the last 10 training episodes first
reaches 475.

    python examples/cartpole_ppo.py [--seeds 3] [--timesteps 100000] [--jobs 2]
"""

import argparse
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import yaml

THRESHOLD = 475.0
HYPERPARAMS = Path(__file__).resolve().parent.parent / "hyperparams" / "ppo.yml"


def linear(start: float):
    """rl-zoo's ``lin_<start>`` schedule: decays linearly from ``start`` to 0."""
    return lambda progress_remaining: progress_remaining * start


def run(policy: str, seed: int, timesteps: int) -> int | None:
    import torch as th
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    import sb3_equivariant  # noqa: F401  (registers "EquivMlpPolicy")

    th.set_num_threads(1)

    class StopAtThreshold(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.returns: list[float] = []
            self.reached_at: int | None = None

        def _on_step(self) -> bool:
            self.returns += [info["episode"]["r"] for info in self.locals["infos"] if "episode" in info]
            if len(self.returns) >= 10 and np.mean(self.returns[-10:]) >= THRESHOLD:
                self.reached_at = self.num_timesteps
                return False
            return True

    params = dict(yaml.safe_load(HYPERPARAMS.read_text())["CartPole-v1"])
    n_envs = params.pop("n_envs")
    params.pop("n_timesteps")
    params.pop("policy")
    for key, value in params.items():
        if isinstance(value, str) and value.startswith("lin_"):
            params[key] = linear(float(value[4:]))
    env = make_vec_env("CartPole-v1", n_envs=n_envs, seed=seed)
    model = PPO(policy, env, seed=seed, **params)
    callback = StopAtThreshold()
    model.learn(timesteps, callback=callback)
    return callback.reached_at


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--timesteps", type=int, default=100_000)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    policies = ["EquivMlpPolicy", "MlpPolicy"]
    runs = [(policy, seed) for policy in policies for seed in range(args.seeds)]
    with ProcessPoolExecutor(args.jobs) as pool:
        results = dict(zip(runs, pool.map(run, *zip(*runs), [args.timesteps] * len(runs))))
    print(f"PPO CartPole-v1: timestep at which the mean of the last 10 training episodes first reaches {THRESHOLD:g}")
    print(f"{'seed':>4}  " + "  ".join(f"{p:>15}" for p in policies))
    for seed in range(args.seeds):
        cells = [results[(p, seed)] for p in policies]
        print(f"{seed:>4}  " + "  ".join(f"{c if c is not None else 'not reached':>15}" for c in cells))
    for policy in policies:
        reached = [results[(policy, s)] for s in range(args.seeds) if results[(policy, s)] is not None]
        median = f"{np.median(reached):.0f}" if reached else "-"
        print(f"{policy}: reached in {len(reached)}/{args.seeds} seeds, median {median} timesteps")


if __name__ == "__main__":
    main()

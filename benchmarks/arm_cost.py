"""
Per-step training cost of each arm of the locomotion comparison, measured side by side in one run with 1 thread
for torch and for BLAS: PPO with ``hyperparams/ppo.yml``'s entry of an env (64 x 64 units, symmetric normalisation) as
``EquivMlpPolicy``, ``MlpPolicy``, ``MlpPolicy`` with ``SymmetricRolloutBuffer`` (augmented: every minibatch doubled)
and ``MirrorLossMlpPolicy``. Each repeat trains every arm for the same steps from a fresh model, arms interleaved;
the table gives the median steps per second and the ratio to ``MlpPolicy``. Appends to
``benchmarks/results/arm_cost.md``.

    python benchmarks/arm_cost.py [--env Walker2d-v5] [--steps 8192] [--repeats 3]
"""

import os

# one thread for BLAS too, set before numpy loads it, as in every run of a comparison: threaded BLAS on busy cores is
# several times slower
os.environ.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import torch as th
import yaml
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import sb3_equivariant  # noqa: F401
from sb3_equivariant.buffers import SymmetricRolloutBuffer
from sb3_equivariant.vec_normalize import SymmetricVecNormalize

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "arm_cost.md"
ARMS = {
    "EquivMlpPolicy": ("EquivMlpPolicy", {}),
    "MlpPolicy": ("MlpPolicy", {}),
    "augmented": ("MlpPolicy", {"rollout_buffer_class": SymmetricRolloutBuffer}),
    "mirror-loss": ("MirrorLossMlpPolicy", {}),
}


def ppo_params(env_id: str) -> dict:
    """The env's ``hyperparams/ppo.yml`` entry as PPO arguments (schedules and ``policy_kwargs`` as rl_zoo3 reads them)."""
    params = dict(yaml.safe_load((ROOT / "hyperparams" / "ppo.yml").read_text())[env_id])
    for key in ("n_envs", "n_timesteps", "policy", "callback", "normalize"):
        params.pop(key, None)
    params["policy_kwargs"] = eval(params.get("policy_kwargs", "dict()"))
    return ExperimentManager._preprocess_schedules(params)


def steps_per_second(env_id: str, arm: str, steps: int, seed: int) -> float:
    policy, extra = ARMS[arm]
    env = SymmetricVecNormalize(make_vec_env(env_id, n_envs=1, seed=seed))
    model = PPO(policy, env, seed=seed, device="cpu", **ppo_params(env_id), **extra)
    start = time.perf_counter()
    model.learn(steps)
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Walker2d-v5")
    parser.add_argument("--steps", type=int, default=8192)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    th.set_num_threads(1)
    rates: dict[str, list[float]] = {arm: [] for arm in ARMS}
    for repeat in range(args.repeats):
        for arm in ARMS:
            rates[arm].append(steps_per_second(args.env, arm, args.steps, seed=repeat))
            print(f"repeat {repeat}: {arm} {rates[arm][-1]:.0f} steps/s", file=sys.stderr, flush=True)
    plain = statistics.median(rates["MlpPolicy"])
    lines = [
        f"## PPO on {args.env}",
        "",
        f"Command: `python benchmarks/arm_cost.py --env {args.env} --steps {args.steps} --repeats {args.repeats}` "
        f"({platform.processor() or platform.machine()}, torch {th.__version__}, 1 thread for torch and for BLAS). "
        f"Median of {args.repeats} interleaved repeats of training a fresh model; time includes collecting the rollouts "
        "and the updates.",
        "",
        "| arm | steps/s | time per step / MlpPolicy's | repeats (steps/s) |",
        "|---|---|---|---|",
    ]
    for arm, values in rates.items():
        median = statistics.median(values)
        lines.append(f"| {arm} | {median:.0f} | {plain / median:.2f}x | {', '.join(f'{v:.0f}' for v in values)} |")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    header = "# Per-step cost of the comparison's arms\n\n" if not RESULTS.exists() else ""
    with RESULTS.open("a") as f:
        f.write(header + "\n".join(lines) + "\n\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

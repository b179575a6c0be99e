"""
Per-step training cost on a goal task, measured side by side in one run with 1 thread for torch and for BLAS: SAC +
HER with the env's ``hyperparams/sac.yml`` entry (64 x 64 units) as ``EquivMultiInputPolicy``, ``MultiInputPolicy``
and ``MultiInputPolicy`` with ``SymmetricHerReplayBuffer`` (symmetric HER: every stored transition with its group
images, so it stores ``|G|`` transitions per env step; the time per env step is what the table gives, and the time per
stored transition is that divided by ``|G|``). Each repeat trains every arm for the same steps from a fresh model past
its random-action warm-up (``learning_starts``), arms interleaved; the table gives the median steps per second and the
ratio to ``MultiInputPolicy``. Writes its section of ``benchmarks/results/goals_cost.md`` (one per env, replaced by a re-run).

    python benchmarks/goals_cost.py [--env PointMaze_UMaze-v3] [--steps 3000] [--repeats 3] [--machine 'what else ran']
"""

import os

# one thread for BLAS too, set before numpy loads it, as in every run of a comparison
os.environ.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")

import argparse
import platform
import shlex
import statistics
import sys
import time
from pathlib import Path

import gymnasium as gym
import torch as th
import yaml
from stable_baselines3 import SAC, HerReplayBuffer

import sb3_equivariant  # noqa: F401  (registers the policies, PointGoal-v0 and the groups)
from sb3_equivariant.buffers import SymmetricHerReplayBuffer
from sb3_equivariant.extras import env_packages
from sb3_equivariant.groups import get_group
from sb3_equivariant.wrappers import SuccessInfo

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "goals_cost.md"
ARMS = {
    "EquivMultiInputPolicy": ("EquivMultiInputPolicy", HerReplayBuffer),
    "MultiInputPolicy": ("MultiInputPolicy", HerReplayBuffer),
    "augmented": ("MultiInputPolicy", SymmetricHerReplayBuffer),
}


def sac_params(env_id: str) -> dict:
    """The env's ``hyperparams/sac.yml`` entry as SAC arguments (``policy_kwargs`` and the HER settings evaluated)."""
    params = dict(yaml.safe_load((ROOT / "hyperparams" / "sac.yml").read_text())[env_id])
    for key in ("n_timesteps", "policy", "callback", "env_wrapper", "replay_buffer_class"):
        params.pop(key, None)
    for key in ("policy_kwargs", "replay_buffer_kwargs"):
        params[key] = eval(params.get(key, "dict()"))
    return params


def steps_per_second(env_id: str, arm: str, steps: int, seed: int) -> float:
    policy, buffer = ARMS[arm]
    params = sac_params(env_id)
    model = SAC(policy, SuccessInfo(gym.make(env_id)), replay_buffer_class=buffer, seed=seed, device="cpu", **params)
    model.learn(params["learning_starts"])  # random actions, no updates: not timed
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="PointMaze_UMaze-v3")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--machine", default="nothing else running", help="what else ran on the machine meanwhile")
    args = parser.parse_args()
    for package in env_packages(args.env)[1:]:
        __import__(package)
    th.set_num_threads(1)
    rates: dict[str, list[float]] = {arm: [] for arm in ARMS}
    for repeat in range(args.repeats):
        for arm in ARMS:
            rates[arm].append(steps_per_second(args.env, arm, args.steps, seed=repeat))
            print(f"repeat {repeat}: {arm} {rates[arm][-1]:.1f} steps/s", file=sys.stderr, flush=True)
    plain = statistics.median(rates["MultiInputPolicy"])
    order = get_group(args.env).order
    lines = [
        f"## SAC + HER on {args.env} (group of order {order})",
        "",
        f"Command: `python benchmarks/goals_cost.py {shlex.join(sys.argv[1:])}` "
        f"({platform.processor() or platform.machine()}, torch {th.__version__}, 1 thread for torch and for BLAS, "
        f"{args.machine}). "
        f"Median of {args.repeats} interleaved repeats of {args.steps} training steps of a fresh model after its "
        "warm-up; time includes stepping the env, storing and one gradient step per env step. `augmented` stores "
        f"{order} transitions per env step.",
        "",
        "| arm | env steps/s | time per env step / MultiInputPolicy's | repeats (steps/s) |",
        "|---|---|---|---|",
    ]
    for arm, values in rates.items():
        median = statistics.median(values)
        lines.append(f"| {arm} | {median:.1f} | {plain / median:.2f}x | {', '.join(f'{v:.1f}' for v in values)} |")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    sections = (RESULTS.read_text() if RESULTS.exists() else "").split("\n## ")[1:]
    kept = ["## " + part.rstrip("\n") for part in sections if not part.startswith(f"SAC + HER on {args.env} ")]
    RESULTS.write_text("\n\n".join(["# Per-step cost on goal tasks", *kept, "\n".join(lines)]) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

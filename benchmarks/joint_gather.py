"""
What one gather for an actor-critic policy's networks saves: PPO's updates (``model.train()`` on one collected rollout,
2 epochs) with the policy's ``JointGather`` against the same policy whose networks each gather their own weights
(``policy.joint = JointGather([])``), and against the plain policy, all three in one process, in alternating
rounds, 1 thread. Both equivariant arms train to the same bits; only the time differs. PPO: ``hyperparams/ppo.yml``'s
Ant-v5 entry (64 x 64) on each env. Writes ``benchmarks/results/joint_gather.md``.

    python benchmarks/joint_gather.py [--rounds 40] [--envs Ant-v5,Humanoid-v5]
"""

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import torch as th

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "joint_gather.md"
ARMS = ("plain", "joint", "apart")


def _models(env_id: str) -> dict:
    from scale import _train_model

    from sb3_equivariant.nn import JointGather

    models = {}
    for arm in ARMS:
        model = _train_model("MlpPolicy" if arm == "plain" else "EquivMlpPolicy", env_id, seed=0)
        model.n_epochs = 2
        if arm == "apart":
            model.policy.joint = JointGather([])
        model.learn(model.n_steps)  # one rollout to update on
        models[arm] = model
    return models


def row(env_id: str, rounds: int) -> str:
    models = _models(env_id)
    seconds: dict[str, list[float]] = {arm: [] for arm in ARMS}
    for r in range(rounds):
        for arm in ARMS if r % 2 == 0 else ARMS[::-1]:
            start = time.perf_counter()
            models[arm].train()
            seconds[arm].append(time.perf_counter() - start)

    def ratio(a: str, b: str) -> float:
        return statistics.median(x / y for x, y in zip(seconds[a], seconds[b]))

    ms = {arm: statistics.median(seconds[arm]) * 1e3 for arm in ARMS}
    return (
        f"| {env_id} | {ms['plain']:.0f} | {ms['apart']:.0f} | {ms['joint']:.0f} | {ratio('joint', 'apart'):.3f}x | "
        f"{ratio('apart', 'plain'):.3f}x | {ratio('joint', 'plain'):.3f}x |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=40)
    parser.add_argument("--envs", default="Ant-v5,Humanoid-v5")
    args = parser.parse_args()
    th.set_num_threads(1)
    sys.path.insert(0, str(ROOT / "benchmarks"))
    command = "python benchmarks/joint_gather.py " + " ".join(sys.argv[1:])
    lines = [
        "# One gather for an actor-critic policy's networks",
        "",
        f"Command: `{command.strip()}` ({platform.machine()}, Python {platform.python_version()}, torch {th.__version__}, "
        "1 thread, nothing else running).",
        "",
        f"PPO's updates on one rollout of 2,048 steps (2 epochs of 32 minibatches), {args.rounds} rounds, the arms' order "
        "alternating: median milliseconds per round, and the medians of the rounds' time ratios.",
        "",
        "| env | plain (ms) | separate gathers (ms) | one gather (ms) | one / separate | separate / plain | one / plain |",
        "|---|---|---|---|---|---|---|",
    ]
    for env_id in args.envs.split(","):
        lines.append(row(env_id, args.rounds))
        print(lines[-1], flush=True)
    RESULTS.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

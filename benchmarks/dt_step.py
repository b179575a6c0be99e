"""
Cost of the equivariant Decision Transformer against the standard one (the same code with the trivial group) at
equal width, side by side in one run with 1 torch thread: a training step (forward, backward, gradient clipping,
AdamW) and an evaluation forward pass (a batch of rollouts). Writes ``benchmarks/results/dt_step.md``.

    python benchmarks/dt_step.py [--repeats 5] [--steps 30]
"""

import argparse
import platform
import statistics
import time
from pathlib import Path

import torch as th

from sb3_equivariant.groups import GroupSpec, get_group
from sb3_equivariant.offline.model import DecisionTransformer

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "dt_step.md"


def groups(env_id: str) -> dict[str, GroupSpec]:
    mirror = get_group(env_id)
    return {"dt": GroupSpec.trivial_group(mirror.obs_dim, mirror.action_dim, mirror.action_type), "equiv-dt": mirror}


def batch(group: GroupSpec, size: int, context: int) -> dict[str, th.Tensor]:
    g = th.Generator().manual_seed(0)
    if group.action_type == "discrete":
        actions = th.randint(0, group.action_dim, (size, context), generator=g)
    else:
        actions = th.rand(size, context, group.action_dim, generator=g) * 2 - 1
    return {
        "states": th.randn(size, context, group.obs_dim, generator=g),
        "actions": actions,
        "returns_to_go": th.randn(size, context, 1, generator=g),
        "timesteps": th.zeros(size, context, dtype=th.long),
        "mask": th.ones(size, context),
    }


def time_arms(env_id: str, hidden: int, layers: int, size: int, context: int, steps: int, repeats: int, train: bool):
    """Median over interleaved repeats of the mean time per call, in ms, per arm."""
    arms = {}
    for name, group in groups(env_id).items():
        th.manual_seed(0)
        model = DecisionTransformer(group, hidden=hidden, n_layers=layers)
        optimizer = th.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=1e-4)
        arms[name] = (model, optimizer, batch(group, size, context))

    def call(model, optimizer, data):
        if train:
            model.train()
            out = model(**data)
            loss = out.square().mean()
            optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(model.parameters(), 0.25)
            optimizer.step()
        else:
            model.eval()
            with th.no_grad():
                model(**data)

    times: dict[str, list[float]] = {name: [] for name in arms}
    for _ in range(repeats):
        for name, arm in arms.items():
            for _ in range(3):
                call(*arm)
            start = time.perf_counter()
            for _ in range(steps):
                call(*arm)
            times[name].append((time.perf_counter() - start) / steps * 1e3)
    return {name: statistics.median(t) for name, t in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=30)
    args = parser.parse_args()
    th.set_num_threads(1)
    rows = []
    for env_id in ("InvertedPendulum-v5", "CartPole-v1"):
        for hidden, layers in ((128, 3), (64, 3)):
            for what, size, train, target in (
                ("training step, batch 64", 64, True, "<= 1.25x"),
                ("evaluation forward, 10 rollouts", 10, False, ""),
            ):
                t = time_arms(env_id, hidden, layers, size, 20, args.steps, args.repeats, train)
                ratio = t["equiv-dt"] / t["dt"]
                times = f"{t['dt']:.2f} | {t['equiv-dt']:.2f} | {ratio:.3f}x"
                rows.append(f"| {env_id} | {hidden} x {layers} | {what} | {times} | {target} |")
                print(rows[-1], flush=True)
    text = "\n".join(
        [
            "# Decision Transformer step time: equivariant vs standard",
            "",
            f"Command: `python benchmarks/dt_step.py --repeats {args.repeats} --steps {args.steps}` (1 torch thread, "
            f"{platform.machine()}, Python {platform.python_version()}, torch {th.__version__}). Context K = 20 "
            "(60 tokens), 1 head; the standard DT is the same class with the trivial group (its weights are its "
            "parameters, no gather). Medians over interleaved repeats; ratio = equivariant / standard.",
            "",
            "| env | hidden x layers | measurement | dt (ms) | equiv-dt (ms) | ratio | target |",
            "|---|---|---|---|---|---|---|",
            *rows,
            "",
        ]
    )
    RESULTS.write_text(text)
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()

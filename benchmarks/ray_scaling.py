"""
What running a comparison's runs as Ray tasks costs against local child processes: many tiny PPO CartPole runs (the
training itself is a few seconds, so the per-run overhead shows), through the runner with each backend, side by side
in one process and interleaved, with as many runs at a time as the local Ray instance has CPUs. Per run: wall time
(start to record), the command's own time on the worker, the difference (scheduling, worker start, shipping the
files back and writing them), and the bytes shipped; for the driver, the time of one poll of a task in flight.
Appends to ``benchmarks/results/ray_scaling.md``.

    python benchmarks/ray_scaling.py [--runs 12] [--timesteps 512] [--cpus 2] [--repeats 2]
"""

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import ray

from sb3_equivariant.experiments.backends import ProcessBackend
from sb3_equivariant.experiments.folder import output_folder
from sb3_equivariant.experiments.ray_backend import RayBackend
from sb3_equivariant.experiments.runner import Runner
from sb3_equivariant.experiments.runs import Run
from sb3_equivariant.experiments.zoo import ZooSettings, prepare

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "ray_scaling.md"


def batch(backend, spec, runs: int, jobs: int) -> dict:
    """``runs`` runs through the runner on ``backend``: wall time of the batch and per run."""
    settings = {"command": "compare", "version": "0", "arms": {"EquivMlpPolicy": {}}}
    with tempfile.TemporaryDirectory() as root, output_folder(Path(root), settings) as folder:
        planned = [Run("EquivMlpPolicy", seed, folder.path) for seed in range(runs)]
        runner = Runner(spec, jobs, folder, progress_every=1e9, backend=backend)
        start = time.monotonic()
        results, failures = runner.run_all(planned)
        wall = time.monotonic() - start
    assert not failures and len(results) == runs, failures
    return {"wall": wall, "per_run": runner.wall_times}


def poll_seconds(repeats: int = 2000) -> float:
    """Seconds of one ``ray.wait(timeout=0)`` on a task in flight: what the driver spends per task per loop."""

    @ray.remote(num_cpus=1)
    def sleep() -> None:
        time.sleep(30)

    ref = sleep.remote()
    start = time.perf_counter()
    for _ in range(repeats):
        ray.wait([ref], timeout=0)
    seconds = (time.perf_counter() - start) / repeats
    ray.cancel(ref, force=True)
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=12)
    parser.add_argument("--timesteps", type=int, default=512)
    parser.add_argument("--cpus", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    os.environ.pop("RAY_ADDRESS", None)
    settings = ZooSettings(
        algo="ppo",
        env_id="CartPole-v1",
        seeds=1,
        timesteps=args.timesteps,
        jobs=args.cpus,
        eval_freq=args.timesteps // 2,
        eval_episodes=1,
    )
    zoo = prepare(settings, ["EquivMlpPolicy"])
    spec = zoo.kind()
    local, on_ray, shipped = [], [], []
    start = time.monotonic()
    with RayBackend("local", cpus=args.cpus) as backend:
        startup = time.monotonic() - start
        for _ in range(args.repeats):  # interleaved, so that the load of the machine weighs on both alike
            local.append(batch(ProcessBackend(), spec, args.runs, args.cpus))
            started = len(backend.tasks)
            on_ray.append(batch(backend, spec, args.runs, args.cpus))
            shipped += [task.shipment for task in backend.tasks[started:] if task.shipment is not None]
        poll = poll_seconds()
    local_run = statistics.median(t for b in local for t in b["per_run"])
    ray_run = statistics.median(s["seconds"] for s in shipped)
    ray_command = statistics.median(s["command_seconds"] for s in shipped)
    ray_overhead = statistics.median(s["seconds"] - s["command_seconds"] for s in shipped)
    local_wall = statistics.median(b["wall"] for b in local) / args.runs
    ray_wall = statistics.median(b["wall"] for b in on_ray) / args.runs
    size = statistics.median(s["bytes"] for s in shipped)
    load = os.getloadavg()[0]
    command_line = "python benchmarks/ray_scaling.py " + " ".join(sys.argv[1:])
    lines = [
        f"## {args.runs} PPO CartPole-v1 runs of {args.timesteps} timesteps, {args.cpus} at a time, "
        f"{args.repeats} interleaved repeats",
        "",
        f"Command: `{command_line.strip()}` ({platform.machine()}, {os.cpu_count()} cores, Ray {ray.__version__}, "
        f"load average {load:.1f} at the end: the machine was busy with other work, so absolute times are inflated; "
        "the ratios are of batches measured side by side in this one run). Medians over all runs of all repeats.",
        "",
        "| | local processes | Ray tasks (local instance) | Ray / local |",
        "|---|---|---|---|",
        f"| batch wall time / runs | {local_wall:.2f} s | {ray_wall:.2f} s | {ray_wall / local_wall:.2f}x |",
        f"| wall time per run (start to record) | {local_run:.2f} s | {ray_run:.2f} s | {ray_run / local_run:.2f}x |",
        f"| the command on its worker | | {ray_command:.2f} s | |",
        f"| per-run overhead of the Ray path (scheduling, worker, files back) | | {ray_overhead:.2f} s | |",
        f"| bytes shipped back per run (no --ray-keep-models) | | {size / 1024:.0f} KiB | |",
        "",
        f"Starting the local Ray instance: {startup:.1f} s (once per command). One poll of a task in flight by the "
        f"driver (`ray.wait(timeout=0)`): {poll * 1e6:.0f} µs.",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if not RESULTS.exists():
        RESULTS.write_text("# Runs as Ray tasks against local processes\n\n")
    with RESULTS.open("a") as f:
        f.write(text + "\n")


if __name__ == "__main__":
    main()

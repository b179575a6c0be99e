"""
Why a first run can be many times slower than the next: PyTorch uses one thread per core by default, and when the
machine is busy with other work those threads wait for each other on contended cores. Measures SAC training per step
(``EquivMlpPolicy`` on InvertedPendulum-v5, SB3's defaults: 256 x 256 units, one gradient step of batch 256 per env
step) in fresh processes with PyTorch's default threads and with one, on an idle machine and with ``--busy`` processes
spinning on the cores. Writes ``benchmarks/results/threads.md``.

    python benchmarks/threads.py [--steps 200] [--busy 2]
"""

import argparse
import multiprocessing
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "threads.md"
CHILD = """
import sys, time
import torch as th
if sys.argv[1] != "default":
    th.set_num_threads(int(sys.argv[1]))
import sb3_equivariant
from stable_baselines3 import SAC
model = SAC("EquivMlpPolicy", "InvertedPendulum-v5", seed=0)
model.learn(100)  # the learning starts
start = time.perf_counter()
model.learn(int(sys.argv[2]), reset_num_timesteps=False)
print(th.get_num_threads(), (time.perf_counter() - start) / int(sys.argv[2]))
"""


def spin() -> None:
    while True:
        pass


def per_step(threads: str, steps: int) -> tuple[int, float]:
    done = subprocess.run([sys.executable, "-c", CHILD, threads, str(steps)], capture_output=True, text=True, check=True)
    n, seconds = done.stdout.split()
    return int(n), float(seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--busy", type=int, default=os.cpu_count())
    args = parser.parse_args()
    rows = []
    for load in (0, args.busy):
        spinners = [multiprocessing.Process(target=spin, daemon=True) for _ in range(load)]
        for p in spinners:
            p.start()
        try:
            time.sleep(1.0)
            for threads in ("default", "1"):
                n, seconds = per_step(threads, args.steps)
                rows.append((load, threads, n, seconds))
                print(rows[-1], flush=True)
        finally:
            for p in spinners:
                p.terminate()
    lines = [
        "# Threads on a busy machine",
        "",
        f"Command: `python benchmarks/threads.py --steps {args.steps} --busy {args.busy}` "
        f"({platform.processor() or platform.machine()}, {os.cpu_count()} cores). SAC `EquivMlpPolicy` on "
        "InvertedPendulum-v5 with SB3's defaults, time per env step after the learning starts, fresh processes.",
        "",
        "| other busy processes | torch threads | ms per step |",
        "|---|---|---|",
    ]
    lines += [f"| {load} | {n} ({threads}) | {seconds * 1e3:.1f} |" for load, threads, n, seconds in rows]
    RESULTS.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

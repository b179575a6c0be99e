"""
The main job (``make demo``) from several first seeds: does its headline interval, timesteps to an evaluation return
of 475 for EquivMlpPolicy over MlpPolicy, exclude 1 on a fresh run whatever the seeds?

Runs ``sb3-equivariant compare`` with the demo's settings once per first seed (each into its own folder, resumed if
it finished before) and writes ``benchmarks/results/demo_seeds.md``.

    python benchmarks/demo_seeds.py --first-seeds 100 200 300
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "demo_seeds.md"
#: The demo's settings, as the Makefile's ``demo`` target passes them
DEMO = "--algo ppo --env CartPole-v1 --seeds 6 --timesteps 30000 --eval-freq 1500 --eval-episodes 5 --jobs 2".split()


def headline(summary: str) -> str:
    """The summary's ratio of timesteps to threshold, with its interval."""
    found = re.search(r"Timesteps to threshold, EquivMlpPolicy / MlpPolicy: \*\*([^*]+)\*\*", summary)
    return found.group(1) if found else "not reached"


def training_minutes(out: Path, jobs: int = 2) -> float:
    """The runs' wall times (as the runner recorded them) shared among ``jobs``: about the command's time."""
    return sum(json.loads(p.read_text())["wall_time"] for p in out.glob("runs/*/seed*/result.json")) / jobs / 60


def excludes_one(ratio: str) -> bool:
    numbers = [float(x) for x in re.findall(r"[\d.]+", ratio)]
    return len(numbers) == 3 and numbers[2] < 1.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--first-seeds", type=int, nargs="+", default=[100, 200, 300])
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "demo-seeds")
    parser.add_argument("--conditions", default="2 cores, nothing else running", help="what else the machine ran")
    args = parser.parse_args()
    rows = []
    for first in args.first_seeds:
        out = args.out / f"seed{first}"
        start = time.monotonic()
        command = [sys.executable, "-m", "sb3_equivariant.cli", "compare", *DEMO, "--seed", str(first), "--out", str(out)]
        done = subprocess.run(command, capture_output=True, text=True)
        seconds = time.monotonic() - start
        if done.returncode != 0:
            raise SystemExit(f"first seed {first}: {done.stderr.strip().splitlines()[-1]}")
        resumed = "already finished, 0 to go" in done.stdout
        ratio = headline((out / "summary.md").read_text())
        wall = f"{training_minutes(out):.1f} min" + ("" if resumed else f" ({seconds / 60:.1f} min for the command)")
        rows.append(f"| {first} .. {first + 5} | {ratio} | {'yes' if excludes_one(ratio) else 'no'} | {wall} |")
        print(rows[-1], flush=True)
    lines = [
        "# The main job from several first seeds",
        "",
        f"Command: `python benchmarks/demo_seeds.py --first-seeds {' '.join(map(str, args.first_seeds))}`, which runs",
        f"`sb3-equivariant compare {' '.join(DEMO)} --seed FIRST` for each first seed ({args.conditions}).",
        "",
        "Training time: the runs' wall times as the runner recorded them, shared between the 2 jobs.",
        "",
        "| seeds | timesteps to 475, EquivMlpPolicy / MlpPolicy (IQM ratio, 95% interval) | interval excludes 1 | training |",
        "|---|---|---|---|",
        *rows,
        "",
    ]
    RESULTS.write_text("\n".join(lines))


if __name__ == "__main__":
    main()

"""
Where the evaluation success of a goal comparison's runs settles: per run, the mean and the lowest evaluation success
rate over the evaluations from a timestep on, read from the committed run records (``runs/ARM/seedN/result.json``),
and per arm the range of those means. Writes ``benchmarks/results/success_after-FOLDER.md``.

    python benchmarks/success_after.py docs/results/sac-PointMaze_UMaze-v3 --from 25000
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def run_rates(record: dict, start: int) -> np.ndarray:
    """A run's evaluation success rates at the evaluations from ``start`` on."""
    rates = np.asarray(record["eval_successes"], dtype=float)
    rates = rates.mean(axis=1) if rates.ndim > 1 else rates
    return rates[np.asarray(record["eval_timesteps"]) >= start]


def report(folder: Path, start: int) -> str:
    """The Markdown report of ``folder``'s runs from ``start`` on."""
    rows, per_arm = [], {}
    for path in sorted(folder.glob("runs/*/seed*/result.json")):
        record = json.loads(path.read_text())
        rates = run_rates(record, start)
        if not len(rates):
            continue
        arm, seed = path.parent.parent.name, path.parent.name
        per_arm.setdefault(arm, []).append(rates.mean())
        rows.append(f"| {arm} | {seed} | {len(rates)} | {rates.mean():.2f} | {rates.min():.1f} |")
    shown = folder.resolve().relative_to(ROOT) if folder.resolve().is_relative_to(ROOT) else folder
    command = shlex.join(["python", "benchmarks/success_after.py", str(shown), "--from", str(start)])
    arms = [f"| {arm} | {len(means)} | {min(means):.2f} to {max(means):.2f} |" for arm, means in per_arm.items()]
    return "\n".join(
        [
            f"# Evaluation success from {start:,} steps on, `{shown}`",
            "",
            f"Command: `{command}`. Per run: the mean and the lowest evaluation success rate over its evaluations from "
            f"timestep {start:,} on (the run records' `eval_successes`).",
            "",
            "| arm | runs | mean success per run |",
            "|---|---|---|",
            *arms,
            "",
            "| arm | run | evaluations | mean success | lowest |",
            "|---|---|---|---|---|",
            *rows,
            "",
        ]
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("results", type=Path, help="a compare results folder of a goal task")
    parser.add_argument("--from", dest="start", type=int, required=True, help="the first timestep counted")
    args = parser.parse_args(argv)
    if not list(args.results.glob("runs/*/seed*/result.json")):
        sys.exit(f"success_after.py: no run records in {args.results}")
    out = ROOT / "benchmarks" / "results" / f"success_after-{args.results.resolve().name}.md"
    out.write_text(report(args.results, args.start))
    print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()

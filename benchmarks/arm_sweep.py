"""
A sweep over some arms of a finished (or partly finished) comparison, read from its runs' records: the comparison's
summary table for those arms (and reference arms beside them), final and cumulative return as IQM over seeds, and
which swept arm the sweep picks: the best final evaluation return (what the sweep is for: lifting where learning
ends). Writes ``benchmarks/results/NAME.md``.

    python benchmarks/arm_sweep.py docs/results/ppo-Walker2d-v5 --arms A,B,C [--references D,E] --name NAME
"""

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from sb3_equivariant.experiments import stats
from sb3_equivariant.experiments.report import aggregate
from sb3_equivariant.experiments.runs import Run

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", type=Path, help="a compare results folder")
    parser.add_argument("--arms", type=lambda text: text.split(","), required=True, help="comma-separated arms")
    parser.add_argument("--references", type=lambda text: text.split(","), default=[], help="arms shown beside")
    parser.add_argument("--name", required=True, help="the file name under benchmarks/results (without .md)")
    parser.add_argument("--title", default="", help="what is swept, for the heading")
    args = parser.parse_args()
    args.results = args.results.resolve()
    settings = json.loads((args.results / "settings.json").read_text())
    results = []
    for arm in args.arms + args.references:
        for path in sorted(Run(arm, 0, args.results).dir.parent.glob("seed*/result.json")):
            record = json.loads(path.read_text())
            if record.get("status") == "finished":
                results.append(record)
    with tempfile.TemporaryDirectory() as scratch:
        title = f"{args.title or 'Sweep'}: {settings['algo'].upper()} on {settings['env']}, {settings['timesteps']} steps"
        arms = args.arms + args.references
        summary = aggregate(
            results, arms, Path(scratch), title=title, threshold=None, budget=settings["timesteps"], failures=[]
        )
    final = {}
    for arm in args.arms:
        runs = [r for r in results if r["arm"] == arm]
        if runs:
            final[arm] = float(stats.iqm(np.array([r["eval_returns"][-1] for r in runs])))
    best = max(final, key=final.get) if final else None
    relative = args.results.relative_to(ROOT)
    lines = [
        summary.rstrip(),
        "",
        f"Read from the run records in `{relative}` by `python benchmarks/arm_sweep.py {relative} --arms "
        f"{','.join(args.arms)}"
        + (f" --references {','.join(args.references)}" if args.references else "")
        + f" --name {args.name}"
        + (f' --title "{args.title}"' if args.title else "")
        + "`.",
        "",
        f"Picked among {', '.join(args.arms)} (best final evaluation return, IQM over its runs): **{best}**"
        if best
        else "No finished run.",
    ]
    out = ROOT / "benchmarks" / "results" / f"{args.name}.md"
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

"""``dt-compare``: standard vs equivariant Decision Transformer over seeds, through ``compare``'s runner and statistics."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from sb3_equivariant.experiments.compare import Run, aggregate, run_all
from sb3_equivariant.offline.train import MODELS


def dt_command(run: Run, dataset: str, steps: int, conf: Path | None, overrides: dict) -> list[str]:
    """The ``sb3-equivariant dt-train`` command line of one run (one torch thread)."""
    command = [
        sys.executable, "-m", "sb3_equivariant.cli", "dt-train", "--dataset", dataset, "--model", run.arm,
        "--steps", str(steps), "--seed", str(run.seed), "--out", str(run.dir), "--threads", "1",
    ]  # fmt: skip
    if conf is not None:
        command += ["--conf", str(conf)]
    for key, value in overrides.items():
        if value is True:
            command.append(f"--{key.replace('_', '-')}")
        elif value is not None and value is not False:
            command += [f"--{key.replace('_', '-')}", str(value)]
    return command


def dt_compare(dataset: str, seeds: int, steps: int, jobs: int, out: Path, models: list[str] | None = None,
               conf: Path | None = None, **overrides) -> str:  # fmt: skip
    """
    Train each model over seeds ``0 .. seeds-1`` (one process per run, ``jobs`` at a time, finished runs skipped)
    and aggregate evaluation returns, equivariance errors and gradient steps to the threshold (IQM, bootstrap
    intervals, equivariant / standard ratio) into ``out``.

    :param dataset: Minari dataset id
    :param seeds: Seeds per model
    :param steps: Gradient steps per run
    :param jobs: Runs at a time
    :param out: Results folder
    :param models: Among ``dt``, ``equiv-dt`` (default both)
    :param conf: DT YAML file
    :param overrides: ``dt-train`` settings (``eval_every``, ``eval_episodes``, ``hidden``, ...)
    :return: The summary (also in ``out/summary.md``)
    """
    from sb3_equivariant.offline.collect import load_episodes
    from sb3_equivariant.offline.config import dt_settings

    models = list(models or MODELS)
    unknown = [m for m in models if m not in MODELS]
    if unknown:
        raise ValueError(f"unknown models {unknown}; choose among {', '.join(MODELS)}")
    data, _ = load_episodes(dataset)  # a clear error now rather than in every run
    env_id = data.recover_environment(eval_env=True).spec.id
    threshold = dt_settings(env_id, conf, **overrides)["threshold"]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs = [Run(model, seed, out) for model in models for seed in range(seeds)]
    command = lambda run: dt_command(run, dataset, steps, conf, overrides)  # noqa: E731
    results, failures = run_all(runs, command, lambda run: json.loads(run.result.read_text()), jobs)
    if not results:
        raise RuntimeError("every run failed:\n" + "\n".join(failures))
    title = f"Decision Transformer on {dataset} ({env_id}): {', '.join(models)} ({seeds} seeds, {steps} gradient steps)"
    reference = "equiv-dt" if "equiv-dt" in models else models[0]
    summary = aggregate(results, models, out, title, threshold, steps, failures, reference=reference, unit="gradient steps")
    print(summary)
    return summary

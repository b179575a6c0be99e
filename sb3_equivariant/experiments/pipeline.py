"""The sequence every comparison command follows: output folder, runs on a backend, summary, outcome."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from sb3_equivariant.experiments.backends import Backend, ProcessBackend
from sb3_equivariant.experiments.folder import check_folder, output_folder
from sb3_equivariant.experiments.records import FinishedRun, Settings
from sb3_equivariant.experiments.runner import Runner
from sb3_equivariant.experiments.runs import Run, RunKind, check_outcome

#: Writes a comparison's outputs from its finished runs' results and its failures into its folder; returns the summary
Summarize = Callable[[list[FinishedRun], list[str], Path], str]


def run_comparison(
    out: Path,
    settings: Settings,
    kind: RunKind,
    arms: list[str],
    seeds: range,
    *,
    jobs: int,
    summarize: Summarize,
    overwrite: bool = False,
    backend: Backend | None = None,
) -> str:
    """
    Run every (arm, seed) not yet finished in ``out`` and summarise them all; print and return the summary.

    :param out: Results folder (locked for the call; its runs must have been made with ``settings``)
    :param settings: The comparison's settings
    :param kind: The kind of run
    :param arms: The arms, in the summary's order
    :param seeds: The seeds of every arm
    :param jobs: Runs at a time
    :param summarize: Writes the outputs and returns the summary
    :param overwrite: Delete what ``out`` holds first
    :param backend: Where the runs execute (default: local child processes)
    :raises IncompleteResults: if a run failed or an arm has no finished run (after writing the summary)
    """
    check_folder(out, settings["command"])  # before a Ray backend takes its time to start
    with backend or ProcessBackend() as backend, output_folder(out, settings, overwrite) as folder:
        runs = [Run(arm, s, folder.path) for arm in arms for s in seeds]
        results, failures = Runner(kind, jobs, folder, backend=backend).run_all(runs)
        with folder.outputs():
            summary = summarize(results, failures, folder.path)
    out = folder.path
    print(summary, flush=True)
    check_outcome(results, failures, arms, out)
    return summary

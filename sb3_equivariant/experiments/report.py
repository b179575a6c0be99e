"""
The report of a comparison: curves on the common evaluation grid, CSVs, ``summary.md`` (IQM over seeds, bootstrap
intervals from 3 seeds on, steps to a threshold and their ratios) and the figures.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sb3_equivariant.experiments import stats
from sb3_equivariant.experiments.records import FinishedRun
from sb3_equivariant.experiments.runs import plural
from sb3_equivariant.files import atomic_write

MIN_SEEDS_FOR_INTERVALS = stats.MIN_RUNS_FOR_INTERVALS


@dataclass
class ArmCurves:
    """One arm's finished runs and their curves on the evaluation grid, one row per run."""

    runs: list[FinishedRun]
    returns: np.ndarray
    cumulative: np.ndarray
    policy_error: np.ndarray
    second_error: np.ndarray  # value (on-policy) or Q (off-policy) invariance error


def step_values(times: list[float], values: list[float], grid: np.ndarray) -> np.ndarray:
    """The last value logged at or before each grid point (``nan`` before the first)."""
    times_a, values_a = np.asarray(times, dtype=float), np.asarray(values, dtype=float)
    index = np.searchsorted(times_a, grid, side="right") - 1
    return np.where(index >= 0, values_a[np.clip(index, 0, None)] if len(values_a) else np.nan, np.nan)


def evaluation_grid(results: list[FinishedRun]) -> np.ndarray:
    """The evaluation timesteps every run shares; runs on different grids were made with different settings."""
    grid = results[0]["eval_timesteps"]
    for result in results[1:]:
        if result["eval_timesteps"] != grid:
            raise RuntimeError(
                f"{result['arm']} seed {result['seed']} was evaluated at other timesteps than {results[0]['arm']} seed "
                f"{results[0]['seed']}: these runs do not belong to one comparison"
            )
    return np.asarray(grid, dtype=float)


def arm_curves(runs: list[FinishedRun], grid: np.ndarray) -> ArmCurves:
    """Put an arm's runs on the grid (episode and equivariance logs as the last value at or before each point)."""
    if not runs:
        empty = np.empty((0, len(grid)))
        return ArmCurves(runs, empty, empty, empty, empty)
    eq = [r["equivariance"] for r in runs]
    second = [next((k for k in ("value", "q") if k in e), None) for e in eq]
    return ArmCurves(
        runs=runs,
        returns=np.array([r["eval_returns"] for r in runs]),
        cumulative=np.array(
            [step_values(r["episodes"].get("timestep", []), r["episodes"].get("cumulative_return", []), grid) for r in runs]
        ),
        policy_error=np.array([step_values(e.get("timestep", []), e.get("policy", []), grid) for e in eq]),
        second_error=np.array(
            [step_values(e.get("timestep", []), e.get(k, []) if k else [], grid) for e, k in zip(eq, second)]
        ),
    )


def _csv_text(header: list[str], rows) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(header)
    writer.writerows(rows)
    return buffer.getvalue()


def write_curves(out: Path, grid: np.ndarray, curves: dict[str, ArmCurves]) -> None:
    """``eval_returns.csv``, ``cumulative_returns.csv`` and ``equivariance.csv``: one row per (arm, seed, timestep)."""

    def rows(values):
        for arm, data in curves.items():
            for i, run in enumerate(data.runs):
                for j, t in enumerate(grid):
                    yield [arm, run["seed"], int(t), *(v[i, j] for v in values(data))]

    atomic_write(out / "eval_returns.csv", _csv_text(["arm", "seed", "timestep", "eval_return"], rows(lambda d: [d.returns])))
    atomic_write(
        out / "cumulative_returns.csv",
        _csv_text(["arm", "seed", "timestep", "cumulative_return"], rows(lambda d: [d.cumulative])),
    )
    atomic_write(
        out / "equivariance.csv",
        _csv_text(
            ["arm", "seed", "timestep", "policy_error", "value_or_q_error"], rows(lambda d: [d.policy_error, d.second_error])
        ),
    )


def cell(values: np.ndarray, digits: int = 1) -> str:
    """IQM over runs, with its 95% bootstrap interval from ``MIN_SEEDS_FOR_INTERVALS`` runs on."""
    if len(values) < MIN_SEEDS_FOR_INTERVALS:
        return f"{float(stats.iqm(np.asarray(values, dtype=float))):.{digits}f}"
    point, low, high = stats.iqm_ci(values)
    return f"{point:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def _last_mean(runs: list[FinishedRun], key: str) -> str:
    """The mean over runs of each run's last ``key`` equivariance error (``-`` when no run measured it)."""
    last = [r["equivariance"][key][-1] for r in runs if r["equivariance"].get(key)]
    return f"{np.mean(last):.1e}" if last else "-"


def _arm_row(arm: str, data: ArmCurves, has_cumulative: bool, has_off_grid: bool) -> list[str]:
    """One arm's cells of the arm table (it has finished runs)."""
    cells = [arm, str(len(data.runs)), cell(data.returns[:, -1])]
    if has_cumulative:
        cells.append(cell(np.nan_to_num(data.cumulative[:, -1])))
    cells.append(_last_mean(data.runs, "policy"))
    if has_off_grid:
        cells.append(_last_mean(data.runs, "policy_off_grid"))
    cells.append(f"{np.median([r['wall_time'] for r in data.runs]) / 60:.1f} min")
    return cells


def arm_table(curves: dict[str, ArmCurves]) -> list[str]:
    """
    Per arm: seeds, final evaluation return, cumulative average return, policy (and off-grid) errors (each run's last
    measurement, which may come after its last evaluation), and the median wall time of a run (as the runner measured
    it, runs sharing the machine with ``--jobs`` others).
    """
    finished = [r for data in curves.values() for r in data.runs]
    has_cumulative = any(r["episodes"] for r in finished)  # training episodes (online runs only)
    has_off_grid = any(r["equivariance"].get("policy_off_grid") for r in finished)  # C_N groups of SO(2)
    header = "| arm | seeds | final evaluation return |" + (" cumulative average return |" if has_cumulative else "")
    header += " policy equivariance error |" + (" off-grid policy error |" if has_off_grid else "")
    header += " wall time per run (median) |"
    lines = [header, "|---" * header.count(" |") + "|"]
    for arm, data in curves.items():
        if not data.runs:
            lines.append(f"| {arm} | 0 | no finished runs |" + " |" * (header.count(" |") - 3))
            continue
        lines.append("| " + " | ".join(_arm_row(arm, data, has_cumulative, has_off_grid)) + " |")
    return lines


#: The evaluation success rate whose timesteps the success section counts
SUCCESS_THRESHOLD = 0.9


def steps_to_threshold(result: FinishedRun, threshold: float, key: str = "eval_returns") -> float | None:
    """
    First evaluation timestep whose mean deterministic return (or another evaluation ``key``: ``eval_successes``)
    reaches the threshold (``None`` if never).
    """
    values: list[float] = result[key]  # type: ignore[literal-required]
    for timestep, value in zip(result["eval_timesteps"], values):
        if value >= threshold:
            return float(timestep)
    return None


def threshold_steps(curves: dict[str, ArmCurves], threshold: float) -> dict[str, list[float | None]]:
    """Each arm's runs' steps to the threshold, in run order (``None`` for a run that never reaches it)."""
    return {arm: [steps_to_threshold(r, threshold) for r in data.runs] for arm, data in curves.items()}


def censored(steps: list[float | None], budget: int) -> np.ndarray:
    """Steps to the threshold with a run that never reaches it counted as the budget."""
    return np.array([budget if s is None else s for s in steps])


def write_threshold_csv(out: Path, curves: dict[str, ArmCurves], steps: dict[str, list[float | None]], unit: str) -> None:
    """``threshold.csv``: one row per (arm, seed), its steps to the threshold (empty if never) and whether it got there."""
    rows = [
        [arm, r["seed"], "" if s is None else int(s), s is not None]
        for arm, data in curves.items()
        for r, s in zip(data.runs, steps[arm])
    ]
    atomic_write(out / "threshold.csv", _csv_text(["arm", "seed", f"{unit.replace(' ', '_')}_to_threshold", "reached"], rows))


def threshold_table(
    curves: dict[str, ArmCurves], steps: dict[str, list[float | None]], threshold: float, *, budget: int, unit: str
) -> list[str]:
    """The section's heading, its words on censoring and one row per arm with finished runs."""
    lines = ["", f"## {unit.capitalize()} to an evaluation return of {threshold:g}", ""]
    lines += [f"A run that never reaches it counts as the budget, {budget} (censored): the IQM of an arm with such runs"]
    lines += ["is a lower bound.", "", f"| arm | reached | IQM {unit} | per seed | first evaluation return |"]
    lines += ["|---|---|---|---|---|"]
    for arm, data in curves.items():
        if not data.runs:
            continue
        per_seed = ", ".join("-" if s is None else str(int(s)) for s in steps[arm])
        reached = sum(s is not None for s in steps[arm])
        first = cell(data.returns[:, 0])
        lines.append(
            f"| {arm} | {reached}/{len(steps[arm])} | {cell(censored(steps[arm], budget), 0)} | {per_seed} | {first} |"
        )
    return lines


def standing_start(curves: dict[str, ArmCurves], threshold: float, unit: str) -> list[str]:
    """A warning when runs meet the threshold at their first evaluation already (nothing when none does)."""
    at_first = [
        (f"{arm} seed {r['seed']}", r["eval_timesteps"][0])
        for arm, data in curves.items()
        for r in data.runs
        if r["eval_returns"][0] >= threshold
    ]
    if not at_first:
        return []
    return [
        "",
        f"**The threshold is already met at the first evaluation** ({int(at_first[0][1])} {unit}) by "
        f"{plural(len(at_first), 'run')} ({', '.join(name for name, _ in at_first)}): reaching it does not show "
        "learning here. "
        "Compare the arms on cumulative average return and final return (the table above) instead.",
    ]


def threshold_ratio(
    label: str, reference: list[float | None], arm: list[float | None], threshold: float, budget: int
) -> list[str]:
    """The IQM ratio of the reference arm's steps to the threshold to an arm's, with its interval from enough seeds."""
    if all(s is None for s in reference + arm):
        return ["", f"{label}: **not reached** (no run of either arm reached {threshold:g})"]
    numerator, denominator = censored(reference, budget), censored(arm, budget)
    if min(len(numerator), len(denominator)) < MIN_SEEDS_FOR_INTERVALS:
        return ["", f"{label}: **{stats.iqm(numerator) / stats.iqm(denominator):.2f}** (IQM ratio)"]
    point, low, high = stats.ratio_ci(numerator, denominator)
    return ["", f"{label}: **{point:.2f} [{low:.2f}, {high:.2f}]** (IQM ratio, 95% interval)"]


def threshold_ratios(
    steps: dict[str, list[float | None]], threshold: float, *, budget: int, unit: str, reference: str, what: str = "threshold"
) -> list[str]:
    """Each arm's ratio to the reference arm (arms without finished runs, and the reference itself, left out)."""
    lines = []
    for arm in steps:
        if arm == reference or not steps.get(arm) or not steps.get(reference):
            continue
        label = f"{unit.capitalize()} to {what}, {reference} / {arm}"
        lines += threshold_ratio(label, steps[reference], steps[arm], threshold, budget)
    return lines


def threshold_section(
    curves: dict[str, ArmCurves], threshold: float, *, budget: int, unit: str, reference: str, out: Path
) -> list[str]:
    """
    Steps to the threshold per arm (a run that never reaches it counts as the budget), the first evaluation's return
    beside it (with a warning when the threshold is met there already: a standing start) and each arm's ratio to the
    reference arm; writes ``threshold.csv``.
    """
    steps = threshold_steps(curves, threshold)
    lines = threshold_table(curves, steps, threshold, budget=budget, unit=unit) + standing_start(curves, threshold, unit)
    write_threshold_csv(out, curves, steps, unit)
    return lines + threshold_ratios(steps, threshold, budget=budget, unit=unit, reference=reference)


def _last(values: list[float]) -> float:
    return float(values[-1]) if values else float("nan")


def _success_row(arm: str, data: ArmCurves, steps: list[float | None], budget: int) -> str:
    """One arm's row of the success table."""
    final = cell(np.array([r["eval_successes"][-1] for r in data.runs]), 2)
    cumulative = np.array([_last(r["episodes"].get("cumulative_success", [])) for r in data.runs])
    training = cell(cumulative, 2) if np.isfinite(cumulative).all() else "-"
    per_seed = ", ".join("-" if s is None else str(int(s)) for s in steps)
    reached = f"{sum(s is not None for s in steps)}/{len(steps)}"
    return f"| {arm} | {final} | {training} | {reached} | {cell(censored(steps, budget), 0)} | {per_seed} |"


def success_section(curves: dict[str, ArmCurves], *, budget: int, unit: str, reference: str) -> list[str]:
    """
    For runs of an env that says whether an episode succeeded (every run has ``eval_successes``): per arm the final
    evaluation success rate, the cumulative success rate of the training episodes, and the timesteps to an evaluation
    success rate of ``SUCCESS_THRESHOLD`` with each arm's ratio to the reference arm. Nothing for other runs.
    """
    runs = [r for data in curves.values() for r in data.runs]
    if not runs or not all(r.get("eval_successes") for r in runs):
        return []
    steps = {arm: [steps_to_threshold(r, SUCCESS_THRESHOLD, "eval_successes") for r in d.runs] for arm, d in curves.items()}
    lines = ["", "## Success", ""]
    lines += [
        "Evaluation success rate: the share of an evaluation's episodes that the env reports as successful "
        "(`is_success`); cumulative success rate: the share of all training episodes so far (over the whole budget). "
        f"A run whose evaluations never reach a success rate of {SUCCESS_THRESHOLD:g} counts as the budget, {budget} "
        "(censored).",
        "",
        f"| arm | final evaluation success rate | cumulative success rate | reached {SUCCESS_THRESHOLD:g} | "
        f"IQM {unit} to {SUCCESS_THRESHOLD:g} | per seed |",
        "|---|---|---|---|---|---|",
    ]
    lines += [_success_row(arm, data, steps[arm], budget) for arm, data in curves.items() if data.runs]
    what = f"a success rate of {SUCCESS_THRESHOLD:g}"
    return lines + threshold_ratios(steps, SUCCESS_THRESHOLD, budget=budget, unit=unit, reference=reference, what=what)


def words(results: list[FinishedRun]) -> list[str]:
    """What the summary's terms mean: the interquartile mean, and the cumulative average return when logged."""
    text = (
        "The interquartile mean (IQM) is the mean of the middle half of the seeds' values (the lowest and highest "
        "quarters left out), less thrown by one odd seed than the mean."
    )
    if any(r["episodes"] for r in results):
        text += (
            " Cumulative average return: the mean return of all training episodes so far (in the table: over the whole "
            "budget), which counts how fast an arm learned as well as where it ended."
        )
    return [text]


def files_section(finished: bool, threshold: bool, unit: str) -> list[str]:
    """The files of a comparison's folder, as the summary lists them at its end."""
    lines = ["", "## Files", "", "- `summary.md`: this summary"]
    if finished:
        lines += [
            f"- `eval_returns.csv`, `cumulative_returns.csv`, `equivariance.csv`: every run's curves, one row per (arm, "
            f"seed, evaluation {unit.rstrip('s')})",
            *([f"- `threshold.csv`: every run's {unit} to the threshold"] if threshold else []),
            "- `learning_curves.png`, `learning_curves.pdf`: evaluation and cumulative average returns",
            "- `equivariance.png`, `equivariance.pdf`: equivariance errors",
        ]
    lines += [
        "- `settings.json`: the comparison's settings (a re-run with other settings is refused)",
        "- `manifest.json`: every file the comparison wrote (what `--overwrite` deletes)",
        "- `runs/ARM/seedN/`: each run's record (`result.json`), log and files",
    ]
    return lines


def aggregate(
    results: list[FinishedRun],
    arms: list[str],
    out: Path,
    *,
    title: str,
    threshold: float | None,
    budget: int,
    failures: list[str],
    reference: str | None = None,
    unit: str = "timesteps",
) -> str:
    """
    Write the CSVs, ``summary.md`` and the figures of a comparison; returns the summary text.

    :param results: One per finished run
    :param arms: Arms, in table order (an arm without finished runs is listed as such)
    :param out: Results folder
    :param title: Heading
    :param threshold: Evaluation return for the steps-to-threshold table, or ``None``
    :param budget: Budget per run, in ``unit`` (what a run that never reaches the threshold counts as)
    :param failures: Failed runs, listed in the summary
    :param reference: The arm whose steps to threshold are divided by every other arm's (default: the first)
    :param unit: What the x axis counts (``timesteps``; ``gradient steps`` offline)
    """
    reference = reference or arms[0]
    lines = [f"# {title}", ""]
    if results:
        grid = evaluation_grid(results)
        curves = {
            arm: arm_curves(sorted((r for r in results if r["arm"] == arm), key=lambda r: r["seed"]), grid) for arm in arms
        }
        fewest = min(len(data.runs) for data in curves.values() if data.runs)
        intervals = (
            "IQM over seeds with 95% bootstrap intervals."
            if fewest >= MIN_SEEDS_FOR_INTERVALS
            else f"IQM over seeds; no intervals: an arm has {plural(fewest, 'seed')}, and a bootstrap interval needs at "
            f"least {MIN_SEEDS_FOR_INTERVALS} to mean anything."
        )
        lines += [f"{plural(len(results), 'finished run')}; {intervals}", "", *words(results), "", *arm_table(curves)]
        if threshold is not None:
            lines += threshold_section(curves, threshold, budget=budget, unit=unit, reference=reference, out=out)
        lines += success_section(curves, budget=budget, unit=unit, reference=reference)
        write_curves(out, grid, curves)
    else:
        lines += ["No run finished."]
    if failures:
        lines += ["", "## Failed runs", ""] + [f"- {f}" for f in failures]
    lines += files_section(bool(results), threshold is not None, unit)
    summary = "\n".join(lines) + "\n"
    atomic_write(out / "summary.md", summary)
    if results:
        from sb3_equivariant.experiments.plots import plot_comparison

        plot_comparison(grid, curves, out, title=title, threshold=threshold, unit=unit)
    return summary

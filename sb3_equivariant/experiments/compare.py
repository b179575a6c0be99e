"""
``compare``: train several arms (equivariant, plain, augmented) over several seeds with rl_zoo3, one process per
(arm, seed), then aggregate evaluation returns, cumulative average returns, equivariance errors and timesteps to a
threshold with IQMs and bootstrap intervals, into CSVs, ``summary.md`` and PNGs.
"""

from __future__ import annotations

import csv
import glob
import json
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from sb3_equivariant.experiments import stats
from sb3_equivariant.groups import get_group, list_groups

HYPERPARAMS = Path(__file__).resolve().parents[2] / "hyperparams"
OFF_POLICY = {"td3", "ddpg", "sac", "tqc", "dqn", "qrdqn"}
BUFFER = "__import__('sb3_equivariant.buffers', fromlist=['SymmetricReplayBuffer']).SymmetricReplayBuffer"
#: What each arm changes in the YAML entry (rl_zoo3 ``--hyperparams`` values, evaluated by rl_zoo3)
ARMS = {
    "EquivMlpPolicy": {"policy": "'EquivMlpPolicy'"},
    "MlpPolicy": {"policy": "'MlpPolicy'"},
    "augmented": {"policy": "'MlpPolicy'", "replay_buffer_class": BUFFER},
}


def arm_changes(arm: str, entry: dict) -> dict[str, str]:
    """
    What an arm changes in a YAML entry. An arm is one of ``ARMS``, or ``EquivMlpPolicy:GROUP`` for the equivariant
    policy with the registered group GROUP (e.g. ``EquivMlpPolicy:Reacher-v5/C8``), added to the entry's
    ``policy_kwargs``.

    :param arm: The arm
    :param entry: The env's YAML entry
    """
    policy, _, group = arm.partition(":")
    if policy not in ARMS:
        raise ValueError(f"unknown arm {arm!r}; choose among {', '.join(ARMS)}, or EquivMlpPolicy:GROUP")
    if not group:
        return ARMS[policy]
    if policy != "EquivMlpPolicy":
        raise ValueError(f"arm {arm!r}: only EquivMlpPolicy arms take a group")
    get_group(group)  # a clear error for an unregistered name
    kwargs = entry.get("policy_kwargs") or "dict()"
    return {**ARMS[policy], "policy_kwargs": f"dict(**{kwargs}, group={group!r})"}


def default_conf(algo: str) -> Path:
    """The package's YAML file for an algorithm."""
    return HYPERPARAMS / f"{algo}.yml"


def yaml_entry(conf: Path, env_id: str) -> dict:
    """
    One env's entry of an rl-zoo YAML file.

    :param conf: The YAML file
    :param env_id: The env id
    """
    entries = yaml.safe_load(Path(conf).read_text())
    if env_id not in entries:
        raise ValueError(f"{conf} has no entry for {env_id}; it has {', '.join(entries)}")
    return entries[env_id]


def yaml_threshold(entry: dict) -> float | None:
    """The ``CumulativeReturnCallback`` threshold configured in a YAML entry, if any."""
    callbacks = entry.get("callback") or []
    for callback in callbacks if isinstance(callbacks, list) else [callbacks]:
        if isinstance(callback, dict):
            for name, kwargs in callback.items():
                if name.endswith("CumulativeReturnCallback") and kwargs:
                    return kwargs.get("threshold")
    return None


@dataclass(frozen=True)
class Run:
    """One (arm, seed) training run and where its files go."""

    arm: str
    seed: int
    root: Path

    @property
    def dir(self) -> Path:
        return self.root / "runs" / self.arm.replace("/", "-") / f"seed{self.seed}"

    @property
    def result(self) -> Path:
        return self.dir / "result.json"


def command(run: Run, algo: str, env_id: str, conf: Path, timesteps: int, eval_freq: int, eval_episodes: int,
            threshold: float | None, extra: dict[str, str] | None = None) -> list[str]:  # fmt: skip
    """
    The rl_zoo3 command line of one run: the YAML entry with the arm's changes, our callbacks and ``extra``. For an
    env whose group is a subgroup of SO(2) (Reacher), the equivariance callback also logs the off-grid error.
    """
    equivariance = {"eval_freq": eval_freq, "log_path": str(run.dir / "equivariance.csv")}
    if env_id in list_groups() and get_group(env_id).rotation_generator is not None:
        equivariance["off_grid"] = True
    callbacks = [
        {"sb3_equivariant.callbacks.EquivarianceCallback": equivariance},
        {
            "sb3_equivariant.callbacks.CumulativeReturnCallback": {
                "threshold": threshold,
                "log_path": str(run.dir / "episodes.csv"),
            }
        },
    ]
    changes = {**arm_changes(run.arm, yaml_entry(conf, env_id)), **(extra or {}), "callback": repr(callbacks)}
    overrides = [f"{key}:{value}" for key, value in changes.items()]
    return [
        sys.executable, "-m", "rl_zoo3.train", "--algo", algo, "--env", env_id, "--gym-packages", "sb3_equivariant",
        "-conf", str(conf), "-n", str(timesteps), "--seed", str(run.seed), "--eval-freq", str(eval_freq),
        "--eval-episodes", str(eval_episodes), "--n-eval-envs", "1", "--num-threads", "1", "-f", str(run.dir / "zoo"),
        "--verbose", "0", "--hyperparams", *overrides,
    ]  # fmt: skip


def _read_csv(path: Path) -> dict[str, list[float]]:
    if not path.exists():
        return {}
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return {key: [float(row[key]) for row in rows] for key in (rows[0] if rows else {})}


def zoo_result(run: Run, algo: str, env_id: str) -> dict:
    """The result of a finished rl_zoo3 run: its evaluations and our callbacks' CSVs."""
    found = sorted(glob.glob(str(run.dir / "zoo" / algo / f"{env_id}_*" / "evaluations.npz")))
    if not found:
        raise RuntimeError(f"no evaluations.npz under {run.dir / 'zoo'}")
    evaluations = np.load(found[-1])
    return {
        "arm": run.arm,
        "seed": run.seed,
        "eval_timesteps": evaluations["timesteps"].tolist(),
        "eval_returns": evaluations["results"].mean(axis=1).tolist(),
        "episodes": _read_csv(run.dir / "episodes.csv"),
        "equivariance": _read_csv(run.dir / "equivariance.csv"),
    }


def _execute(run: Run, command: list[str], read_result) -> dict:
    run.dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with (run.dir / "log.txt").open("w") as log:
        process = subprocess.run(command, stdout=log, stderr=subprocess.STDOUT)
    if process.returncode != 0:
        raise RuntimeError(f"exit code {process.returncode}, see {run.dir / 'log.txt'}")
    result = {**read_result(run), "wall_time": time.perf_counter() - start}
    partial = run.result.with_suffix(".tmp")
    partial.write_text(json.dumps(result))
    partial.replace(run.result)  # atomic: a run counts as finished only with a complete result
    return result


def run_all(runs: list[Run], command_for, read_result, jobs: int) -> tuple[list[dict], list[str]]:
    """
    Execute the runs, ``jobs`` at a time, skipping finished ones; returns the results and the failures.

    :param runs: The runs
    :param command_for: Run to its command line
    :param read_result: Finished run to its result (``arm``, ``seed``, ``eval_timesteps``, ``eval_returns``,
        ``episodes``, ``equivariance``)
    :param jobs: Runs at a time
    """
    results, failures, todo = [], [], []
    for run in runs:
        if run.result.exists():
            results.append(json.loads(run.result.read_text()))
        else:
            todo.append(run)
    print(f"{len(runs)} runs: {len(results)} already finished, {len(todo)} to go, {jobs} at a time", flush=True)
    start = time.perf_counter()
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(_execute, run, command_for(run), read_result): run for run in todo}
        for done, future in enumerate(as_completed(futures), 1):
            run = futures[future]
            elapsed = time.perf_counter() - start
            try:
                result = future.result()
            except Exception as error:  # one failing run is reported; the others go on
                failures.append(f"{run.arm} seed {run.seed}: {error}")
                print(f"[{done}/{len(todo)}] {run.arm} seed {run.seed} FAILED: {error}", flush=True)
                continue
            results.append(result)
            eta = elapsed / done * (len(todo) - done)
            print(
                f"[{done}/{len(todo)}] {run.arm} seed {run.seed}: final evaluation {result['eval_returns'][-1]:.1f} "
                f"({result['wall_time']:.0f} s; {elapsed:.0f} s elapsed, ~{eta:.0f} s to go)",
                flush=True,
            )
    return results, failures


def _step_values(times: list[float], values: list[float], grid: np.ndarray) -> np.ndarray:
    """The last value logged at or before each grid point (``nan`` before the first)."""
    times_a, values_a = np.asarray(times, dtype=float), np.asarray(values, dtype=float)
    index = np.searchsorted(times_a, grid, side="right") - 1
    return np.where(index >= 0, values_a[np.clip(index, 0, None)] if len(values_a) else np.nan, np.nan)


def timesteps_to_threshold(result: dict, threshold: float) -> float | None:
    """First evaluation timestep whose mean deterministic return reaches the threshold (``None`` if never)."""
    for timestep, value in zip(result["eval_timesteps"], result["eval_returns"]):
        if value >= threshold:
            return float(timestep)
    return None


def _fmt(point: float, low: float, high: float, digits: int = 0) -> str:
    return f"{point:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def aggregate(results: list[dict], arms: list[str], out: Path, title: str, threshold: float | None, timesteps: int,
              failures: list[str], reference: str = "EquivMlpPolicy", unit: str = "timesteps") -> str:  # fmt: skip
    """
    Write the CSVs, ``summary.md`` and the PNGs of a comparison; returns the summary text.

    :param results: One per finished run
    :param arms: Arms, in table order
    :param out: Results folder
    :param title: Heading
    :param threshold: Evaluation return for the steps-to-threshold table, or ``None``
    :param timesteps: Budget per run, in ``unit`` (what a run that never reaches the threshold counts as)
    :param failures: Failed runs, listed in the summary
    :param reference: The arm whose steps to threshold are divided by every other arm's
    :param unit: What the x axis counts (``timesteps``; ``gradient steps`` offline)
    """
    by_arm = {arm: sorted((r for r in results if r["arm"] == arm), key=lambda r: r["seed"]) for arm in arms}
    n_points = min(len(r["eval_timesteps"]) for r in results)
    grid = np.asarray(results[0]["eval_timesteps"][:n_points], dtype=float)
    curves, cumulative, errors = {}, {}, {}
    with (
        (out / "eval_returns.csv").open("w", newline="") as f_eval,
        (out / "cumulative_returns.csv").open("w", newline="") as f_cum,
        (out / "equivariance.csv").open("w", newline="") as f_eq,
    ):
        w_eval, w_cum, w_eq = csv.writer(f_eval), csv.writer(f_cum), csv.writer(f_eq)
        w_eval.writerow(["arm", "seed", "timestep", "eval_return"])
        w_cum.writerow(["arm", "seed", "timestep", "cumulative_return"])
        w_eq.writerow(["arm", "seed", "timestep", "policy_error", "value_or_q_error"])
        for arm, runs in by_arm.items():
            curves[arm] = np.array([r["eval_returns"][:n_points] for r in runs])
            episodes = [r["episodes"] for r in runs]
            cumulative[arm] = np.array(
                [_step_values(e.get("timestep", []), e.get("cumulative_return", []), grid) for e in episodes]
            )
            eq = [r["equivariance"] for r in runs]
            second = [next((k for k in ("value", "q") if k in e), None) for e in eq]
            errors[arm] = (
                np.array([_step_values(e.get("timestep", []), e.get("policy", []), grid) for e in eq]),
                np.array([_step_values(e.get("timestep", []), e.get(k, []) if k else [], grid) for e, k in zip(eq, second)]),
            )
            for i, run in enumerate(runs):
                for j, t in enumerate(grid):
                    w_eval.writerow([arm, run["seed"], int(t), curves[arm][i, j]])
                    w_cum.writerow([arm, run["seed"], int(t), cumulative[arm][i, j]])
                    w_eq.writerow([arm, run["seed"], int(t), errors[arm][0][i, j], errors[arm][1][i, j]])

    lines = [
        f"# {title}",
        "",
        f"{sum(len(r) for r in by_arm.values())} runs; IQM over seeds with 95% bootstrap intervals.",
        "",
    ]
    has_cumulative = any(r["episodes"] for r in results)  # training episodes (online runs only)
    cumulative_header = " cumulative average return |" if has_cumulative else ""
    has_off_grid = any(r["equivariance"].get("policy_off_grid") for r in results)  # C_N groups of SO(2)
    off_grid_header = " off-grid policy error |" if has_off_grid else ""
    lines += [f"| arm | seeds | final evaluation return |{cumulative_header} policy equivariance error |{off_grid_header}"]
    lines += ["|---|---|---|---|" + ("---|" if has_cumulative else "") + ("---|" if has_off_grid else "")]
    for arm in arms:
        if not by_arm[arm]:
            continue
        final = stats.iqm_ci(curves[arm][:, -1])
        cum = stats.iqm_ci(np.nan_to_num(cumulative[arm][:, -1]))
        err = np.nanmean(errors[arm][0][:, -1]) if np.isfinite(errors[arm][0][:, -1]).any() else float("nan")
        cum_cell = f" {_fmt(*cum, 1)} |" if has_cumulative else ""
        off_grid = [r["equivariance"]["policy_off_grid"][-1] for r in by_arm[arm] if r["equivariance"].get("policy_off_grid")]
        off_grid_cell = f" {np.mean(off_grid):.1e} |" if has_off_grid else ""
        lines.append(f"| {arm} | {len(by_arm[arm])} | {_fmt(*final, 1)} |{cum_cell} {err:.1e} |{off_grid_cell}")
    to_threshold: dict[str, np.ndarray] = {}
    if threshold is not None:
        lines += ["", f"## {unit.capitalize()} to an evaluation return of {threshold:g}", ""]
        lines += [
            f"A run that never reaches it counts as the budget, {timesteps} (censored): the IQM of an arm with such runs"
        ]
        lines += ["is a lower bound.", "", f"| arm | reached | IQM {unit} | per seed |", "|---|---|---|---|"]
        with (out / "threshold.csv").open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["arm", "seed", f"{unit.replace(' ', '_')}_to_threshold", "reached"])
            for arm in arms:
                steps = [timesteps_to_threshold(r, threshold) for r in by_arm[arm]]
                for r, s in zip(by_arm[arm], steps):
                    writer.writerow([arm, r["seed"], "" if s is None else int(s), s is not None])
                if not steps:
                    continue
                to_threshold[arm] = np.array([timesteps if s is None else s for s in steps])
                per_seed = ", ".join("-" if s is None else str(int(s)) for s in steps)
                reached = sum(s is not None for s in steps)
                lines.append(f"| {arm} | {reached}/{len(steps)} | {_fmt(*stats.iqm_ci(to_threshold[arm]))} | {per_seed} |")
        for arm in arms:
            if arm != reference and arm in to_threshold and reference in to_threshold:
                ratio = stats.ratio_ci(to_threshold[reference], to_threshold[arm])
                lines += [
                    "",
                    f"{unit.capitalize()} to threshold, {reference} / {arm}: **{_fmt(*ratio, 2)}** (IQM ratio, 95% interval)",
                ]
    if failures:
        lines += ["", "## Failed runs", ""] + [f"- {f}" for f in failures]
    summary = "\n".join(lines) + "\n"
    (out / "summary.md").write_text(summary)
    from sb3_equivariant.experiments.plots import plot_comparison

    plot_comparison(grid, curves, cumulative if has_cumulative else None, errors, out, title, threshold, unit)
    return summary


def compare(algo: str, env_id: str, seeds: int, timesteps: int, jobs: int, arms: list[str], out: Path,
            conf: Path | None = None, eval_freq: int | None = None, eval_episodes: int = 10,
            threshold: float | None = None) -> str:  # fmt: skip
    """
    Run and aggregate a comparison; see the module docstring. Re-running skips finished runs.

    :param algo: rl_zoo3 algorithm name (``ppo``, ``td3``, ...)
    :param env_id: Gymnasium id with an entry in the YAML file
    :param seeds: Seeds per arm (0 .. seeds-1)
    :param timesteps: Training budget per run
    :param jobs: Runs at a time (one process each, one torch thread each)
    :param arms: Among ``EquivMlpPolicy``, ``EquivMlpPolicy:GROUP``, ``MlpPolicy``, ``augmented`` (off-policy only);
        the first one's timesteps to threshold are divided by each other's
    :param out: Results folder
    :param conf: rl-zoo YAML file (default: the package's)
    :param eval_freq: Timesteps between deterministic evaluations (default: timesteps / 20)
    :param eval_episodes: Episodes per evaluation
    :param threshold: Return for timesteps-to-threshold (default: the YAML's ``CumulativeReturnCallback`` threshold)
    :return: The summary (also in ``out/summary.md``)
    """
    if "augmented" in arms and algo not in OFF_POLICY:
        raise ValueError(f"the augmented arm needs a replay buffer (off-policy algorithms), not {algo}")
    conf = Path(conf) if conf is not None else default_conf(algo)
    entry = yaml_entry(conf, env_id)
    for arm in arms:
        arm_changes(arm, entry)  # a clear error for an unknown arm or group before any run starts
    threshold = threshold if threshold is not None else yaml_threshold(entry)
    eval_freq = eval_freq or max(timesteps // 20, 1)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs = [Run(arm, seed, out) for arm in arms for seed in range(seeds)]
    results, failures = run_all(
        runs,
        lambda run: command(run, algo, env_id, conf, timesteps, eval_freq, eval_episodes, threshold),
        lambda run: zoo_result(run, algo, env_id),
        jobs,
    )
    if not results:
        raise RuntimeError("every run failed:\n" + "\n".join(failures))
    title = f"{algo.upper()} on {env_id}: {', '.join(arms)} ({seeds} seeds, {timesteps} steps)"
    summary = aggregate(results, arms, out, title, threshold, timesteps, failures, reference=arms[0])
    print(summary)
    return summary

"""
Comparisons through rl_zoo3: the settings every comparison shares (``ZooSettings``), its checked runs (``prepare``
gives ``ZooRuns``), a run's training command (rl_zoo3's train through ``sb3_equivariant.experiments.zoo_train``, which
reads the package's YAML keys), and reading what rl_zoo3 wrote into the run's own folder.
"""

from __future__ import annotations

import csv
import json
import sys
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import cast

import numpy as np

import sb3_equivariant
from sb3_equivariant.errors import UserError, require_finite, require_non_negative, require_positive
from sb3_equivariant.experiments.arms import Arm, arm_changes, arm_form, arm_group, as_arm, check_arm_groups, measured_group
from sb3_equivariant.experiments.entries import (
    algorithm_class,
    changed_entry,
    check_env,
    check_keys,
    check_zoo_yaml_name,
    default_conf,
    parse_hyperparams,
    require_budget,
    yaml_entry,
    yaml_threshold,
)
from sb3_equivariant.experiments.records import RunResult, Settings
from sb3_equivariant.experiments.runs import Run, RunKind
from sb3_equivariant.extras import env_packages
from sb3_equivariant.groups import GroupRecord, GroupSpec, RotationSpec, Symmetry, find_group

#: The models of a run that its result is not read from (the final model is: its timesteps, the generalisation test):
#: rl_zoo3's best model, checkpoints and replay buffers
MODELS = ("zoo/*/*/best_model.zip", "zoo/*/*/rl_model_*", "zoo/*/*/*replay_buffer*")


def _rotates(group: Symmetry) -> bool:
    """Whether a group is SO(2), O(2) or a C_N subgroup of SO(2): its policies' error at other angles is measured."""
    return isinstance(group, RotationSpec) or (isinstance(group, GroupSpec) and group.rotation_generator is not None)


def _record(group: Symmetry | None) -> GroupRecord | None:
    return None if group is None else group.to_record()


@dataclass(frozen=True, kw_only=True)
class ZooSettings:
    """
    What every rl_zoo3 comparison (``compare``, ``generalize``) runs with, checked when made: positive numbers, seeds
    that numpy takes, an ``eval_freq`` within the budget; ``UserError`` naming what is wrong.

    :param algo: rl_zoo3 algorithm name (``ppo``, ``td3``, ...)
    :param env_id: Gymnasium id with an entry in the YAML file
    :param seeds: Seeds per arm (``seed`` .. ``seed + seeds - 1``)
    :param timesteps: Training budget per run
    :param jobs: Runs at a time (one process each, one torch thread each)
    :param eval_episodes: Episodes per evaluation (each command says of which evaluations)
    :param seed: The first seed
    :param eval_freq: Timesteps between deterministic evaluations during training (``None``: the command's default,
        set with ``with_eval_freq``)
    :param conf: rl-zoo YAML file (``None``: the package's for ``algo``)
    :param hyperparams: Changes to the YAML entry for every arm, as rl_zoo3's ``key:value``
    """

    algo: str
    env_id: str
    seeds: int
    timesteps: int
    jobs: int
    eval_episodes: int
    seed: int = 0
    eval_freq: int | None = None
    conf: Path | None = None
    hyperparams: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        eval_freq = {} if self.eval_freq is None else {"eval_freq": self.eval_freq}
        require_positive(
            seeds=self.seeds, timesteps=self.timesteps, jobs=self.jobs, **eval_freq, eval_episodes=self.eval_episodes
        )
        require_non_negative(seed=self.seed)
        if self.seed + self.seeds > 2**32:
            last = self.seed + self.seeds - 1
            raise UserError(f"seeds go up to {last}, but a seed must be below 2**32 = {2**32} (numpy's limit)")
        if self.eval_freq is not None and self.eval_freq > self.timesteps:
            raise UserError(
                f"eval_freq {self.eval_freq} is larger than the budget of {self.timesteps} timesteps: no evaluation would run"
            )

    @property
    def seed_range(self) -> range:
        """The seeds of every arm."""
        return range(self.seed, self.seed + self.seeds)

    def with_eval_freq(self, evaluations: int) -> ZooSettings:
        """
        These settings with ``eval_freq`` set: the given one, or else ``timesteps // evaluations`` (at least 1).

        :param evaluations: Evaluations per run of the command's default
        """
        if self.eval_freq is not None:
            return self
        return replace(self, eval_freq=max(self.timesteps // evaluations, 1))


@dataclass(frozen=True)
class ZooRuns:
    """
    The rl_zoo3 runs of one comparison, as ``prepare`` checked them: what every run's command line and result depend on.

    :param settings: The comparison's settings (with an ``eval_freq``)
    :param conf: The rl-zoo YAML file
    :param entry: The env's entry, with ``overrides``
    :param overrides: The user's ``--hyperparams`` (unevaluated values)
    :param arms: The arms by name, parsed, in the comparison's order
    :param changes: Each arm's changes to the entry (``arms.arm_changes``), by name
    :param threshold: Return for the cumulative-return callback's timesteps to threshold (``None``: none)
    :param extra: Further ``--hyperparams`` of every run, after the arm's changes (e.g. an ``env_wrapper``)
    """

    settings: ZooSettings
    conf: Path
    entry: dict
    overrides: dict[str, str]
    arms: dict[str, Arm]
    changes: dict[str, dict[str, str]]
    threshold: float | None
    extra: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.settings.eval_freq is None:
            raise ValueError("the settings of ZooRuns need an eval_freq: set the command's default with with_eval_freq")

    @property
    def eval_freq(self) -> int:
        """``--eval-freq`` of each run."""
        return cast(int, self.settings.eval_freq)  # never None: checked when made

    def folder_settings(self, command_name: str, **specific: int | float | None) -> Settings:
        """
        The settings the comparison's folder keeps: what is shared, the command's ``specific`` settings, and per arm
        its changes and group.
        """
        env_id = self.settings.env_id
        shared: Settings = {
            "command": command_name,
            "algo": self.settings.algo,
            "env": env_id,
            "timesteps": self.settings.timesteps,
            "eval_freq": self.eval_freq,
            "hyperparams": self.overrides,
            "yaml_entry": self.entry,
            "group": _record(find_group(env_id)),
            "version": sb3_equivariant.__version__,
            "arms": {
                arm: {"changes": changes, "group": _record(arm_group(self.arms[arm], env_id))}
                for arm, changes in self.changes.items()
            },
        }
        return cast(Settings, {**shared, **specific})

    def command(self, run: Run) -> list[str]:
        """
        The training command line of one run, rl_zoo3.train's arguments to ``sb3_equivariant.experiments.zoo_train``:
        the entry with the user's overrides, the arm's changes, ``extra`` and our callbacks. For an env whose group is a
        subgroup of SO(2) (Reacher), the equivariance callback also logs the off-grid error.
        """
        settings = self.settings
        equivariance: dict[str, object] = {"eval_freq": self.eval_freq, "log_path": str(run.dir / "equivariance.csv")}
        group = find_group(settings.env_id)
        if group is not None and _rotates(group):
            equivariance["off_grid"] = True
        returns = {"threshold": self.threshold, "log_path": str(run.dir / "episodes.csv")}
        callbacks: list[dict] = [{"sb3_equivariant.callbacks.CumulativeReturnCallback": returns}]
        if (
            measured_group(self.arms[run.arm], settings.env_id) is not None
        ):  # a plain arm on an env without a group has nothing to measure
            callbacks.insert(0, {"sb3_equivariant.callbacks.EquivarianceCallback": equivariance})
        changes = {**self.overrides, **self.changes[run.arm], **self.extra, "callback": repr(callbacks)}
        arguments = [f"{key}:{value}" for key, value in changes.items()]
        return [
            sys.executable, "-m", "sb3_equivariant.experiments.zoo_train", "--algo", settings.algo, "--env", settings.env_id,
            "--gym-packages", *env_packages(settings.env_id), "-conf", str(self.conf), "-n", str(settings.timesteps), "--seed",
            str(run.seed), "--eval-freq", str(self.eval_freq), "--eval-episodes", str(settings.eval_episodes),
            "--n-eval-envs", "1", "--num-threads", "1", "-f", str(run.dir / "zoo"), "--verbose", "0", "--hyperparams",
            *arguments,
        ]  # fmt: skip

    def kind(self, read: Callable[[Run], RunResult] | None = None, numbers: tuple[str, ...] = ()) -> RunKind:
        """
        These runs for the runner.

        :param read: Run to its result (default: ``zoo_result``)
        :param numbers: Keys of further numbers a result must hold
        """
        algo, env_id, timesteps = self.settings.algo, self.settings.env_id, self.settings.timesteps
        step = evaluation_step(self.eval_freq, int(self.entry.get("n_envs", 1)))

        def incomplete(result: RunResult) -> str | None:
            values = [result.get(key) for key in numbers]
            damaged = [k for k, v in zip(numbers, values) if isinstance(v, bool) or not isinstance(v, float | int)]
            return f"{damaged[0]} is missing or not a number" if damaged else zoo_incomplete(result, timesteps, step)

        return RunKind(
            command=self.command,
            read=read or (lambda run: zoo_result(run, algo, env_id)),
            incomplete=incomplete,
            progress=lambda run: last_timestep(run.dir / "episodes.csv"),
            budget=timesteps,
            models=MODELS,
        )


def _parsed_arms(arms: Sequence[str | Arm], algo: str) -> dict[str, Arm]:
    """The arms by name, each parsed once: distinct, at least one, known, with a form for ``algo``."""
    names = [arm.name if isinstance(arm, Arm) else arm for arm in arms]
    if not names or len(set(names)) != len(names):
        raise UserError(f"arms must be distinct and at least one, not {names}")
    parsed: dict[str, Arm] = {}
    for arm in map(as_arm, arms):  # an unknown arm, or one the algorithm has no form of, is refused before anything else
        arm_form(arm, algo)
        parsed[arm.name] = arm
    return parsed


def prepare(
    settings: ZooSettings,
    arms: Sequence[str | Arm],
    *,
    threshold: float | None = None,
    extra: dict[str, str] | None = None,
) -> ZooRuns:
    """
    What every rl_zoo3 comparison checks before it creates anything, after its settings' numbers (checked when they
    were made), in this order: ``threshold``, the algorithm (one rl_zoo3 has), the arms (distinct, known, with a form
    for the algorithm), the YAML file and its entry, the user's ``--hyperparams`` overrides (keys the algorithm or
    rl_zoo3 takes, values that parse, ``n_timesteps`` in the entry), the env and the arms' groups, widths and clocks;
    ``UserError`` naming what is wrong.

    :param settings: The comparison's settings (with an ``eval_freq``: ``ZooSettings.with_eval_freq``)
    :param arms: The arms (``Arm``, or names: each is parsed here, once)
    :param threshold: Return for timesteps to threshold (default: the YAML's ``CumulativeReturnCallback`` threshold)
    :param extra: Further ``--hyperparams`` of every run
    :return: The runs, each arm's changes computed once
    """
    require_finite(threshold=threshold)
    algo, env_id = settings.algo, settings.env_id
    algorithm_class(algo)  # an unknown algorithm is named as such, before its arms are refused for it
    parsed = _parsed_arms(arms, algo)
    conf = Path(settings.conf) if settings.conf is not None else default_conf(algo)
    overrides = parse_hyperparams(settings.hyperparams)
    entry = yaml_entry(conf, env_id)
    check_zoo_yaml_name(conf, "--conf")
    check_keys(algo, entry, f"{conf}'s entry for {env_id}")
    check_keys(algo, overrides, "--hyperparams")
    entry = changed_entry(entry, overrides)
    require_budget(entry, f"{conf}'s entry for {env_id}", "--timesteps")
    check_env(env_id)
    check_arm_groups(list(parsed.values()), env_id, entry)
    return ZooRuns(
        settings=settings,
        conf=conf,
        entry=entry,
        overrides=overrides,
        arms=parsed,
        changes={name: arm_changes(arm, entry, algo) for name, arm in parsed.items()},
        threshold=threshold if threshold is not None else yaml_threshold(entry),
        extra=extra or {},
    )


def zoo_folder(run: Run, algo: str, env_id: str) -> Path:
    """
    Where rl_zoo3 saved a run: the newest experiment of ``run.dir/zoo`` (``ENV_N``, the env id with ``/`` replaced by
    ``-``). rl_zoo3 numbers an experiment one above the highest there, and the runner deletes what the comparison wrote
    into a run's folder before the run starts, so the newest is the run's own, beside any folder a user kept there.
    """
    name, experiments = env_id.replace("/", "-"), run.dir / "zoo" / algo
    parts = (p.name.rpartition("_") for p in experiments.glob(f"{name}_*"))
    numbers = [int(number) for prefix, _, number in parts if prefix == name and number.isdigit()]
    return experiments / f"{name}_{max(numbers, default=1)}"


def read_csv(path: Path) -> dict[str, list[float]]:
    """A CSV of numbers as columns (empty if the file is missing)."""
    if not path.exists():
        return {}
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return {key: [float(row[key]) for row in rows] for key in (rows[0] if rows else {})}


def zoo_result(run: Run, algo: str, env_id: str) -> RunResult:
    """
    The result of an rl_zoo3 run: its evaluations, the timesteps it trained (from the saved model) and our callbacks'
    CSVs.
    """
    folder = zoo_folder(run, algo, env_id)
    model = folder / f"{env_id.replace('/', '-')}.zip"
    if not (folder / "evaluations.npz").exists() or not model.exists():
        raise RuntimeError(f"rl_zoo3 wrote no evaluations.npz and {model.name} into {folder}")
    with zipfile.ZipFile(model) as archive:
        trained = int(json.loads(archive.read("data"))["num_timesteps"])
    evaluations = np.load(folder / "evaluations.npz")
    result: RunResult = {
        "arm": run.arm,
        "seed": run.seed,
        "timesteps": trained,
        "eval_timesteps": evaluations["timesteps"].tolist(),
        "eval_returns": evaluations["results"].mean(axis=1).tolist(),
        "episodes": read_csv(run.dir / "episodes.csv"),
        "equivariance": read_csv(run.dir / "equivariance.csv"),
    }
    successes = evaluations["successes"] if "successes" in evaluations.files else np.empty(0)
    if successes.size:  # SB3's evaluation keeps the envs' is_success of every evaluation episode
        result["eval_successes"] = successes.mean(axis=1).tolist()
    return result


def evaluation_step(eval_freq: int, n_envs: int) -> int:
    """The timesteps between two of rl_zoo3's evaluations: it evaluates every ``eval_freq // n_envs`` vectorised steps."""
    return max(eval_freq // n_envs, 1) * n_envs


def zoo_incomplete(result: RunResult, timesteps: int, step: int) -> str | None:
    """
    Why an rl_zoo3 result does not prove a complete run: it trained fewer than ``timesteps``, or it lacks one of the
    evaluations every ``step`` timesteps. ``None`` when complete.
    """
    trained = int(result.get("timesteps", 0))
    if trained < timesteps:
        return f"trained {trained:,} of {timesteps:,} timesteps"
    expected = trained // step
    found = len(result.get("eval_timesteps", []))
    if found != expected or found == 0:
        return f"{found} of {expected} evaluations"
    return None


def last_timestep(path: Path) -> int | None:
    """The first column of the last row of a CSV our callbacks append to (how far a run in flight is)."""
    if not path.exists():
        return None
    lines = path.read_text().strip().splitlines()
    return int(float(lines[-1].split(",")[0])) if len(lines) > 1 else None

"""
The rl_zoo3 side of a comparison: the YAML entries, what each arm changes in them per algorithm, the training command
of a run (rl_zoo3's train through ``sb3_equivariant.experiments.zoo_train``, which reads the package's YAML keys), and
reading what rl_zoo3 wrote into the run's own folder.
"""

from __future__ import annotations

import ast
import csv
import json
import math
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import yaml

import sb3_equivariant
from sb3_equivariant.errors import UserError, require_non_negative, require_positive
from sb3_equivariant.experiments.runs import Run, RunSpec
from sb3_equivariant.extras import MissingExtra
from sb3_equivariant.files import package_file
from sb3_equivariant.groups import RotationSpec, get_group, list_groups
from sb3_equivariant.groups.registry import AnyGroup
from sb3_equivariant.groups.spec import CLOCK_SUFFIX
from sb3_equivariant.wrappers import DEFAULT_PERIOD, GaitClock

OFF_POLICY = {"td3", "ddpg", "sac", "tqc", "dqn", "qrdqn"}
#: Dotted class paths as strings, which ``zoo_train`` imports (the saved config.yml keeps the string: rl_zoo3.enjoy
#: looks for ``HerReplayBuffer`` in it)
REPLAY_BUFFER = "'sb3_equivariant.buffers.SymmetricReplayBuffer'"
ROLLOUT_BUFFER = "'sb3_equivariant.buffers.SymmetricRolloutBuffer'"
PLAIN = {"policy": "'MlpPolicy'"}
#: The models of a run that its result is not read from (the final model is: its timesteps, the generalisation test):
#: rl_zoo3's best model, checkpoints and replay buffers
MODELS = ("zoo/*/*/best_model.zip", "zoo/*/*/rl_model_*", "zoo/*/*/*replay_buffer*")
#: What each arm changes in the YAML entry, per algorithm (``None``: every algorithm), as rl_zoo3 ``--hyperparams``
#: values (evaluated by rl_zoo3). No arm changes the entry's ``policy_kwargs``: every arm has the same hidden units
#: unless its name asks for others (``parse_arm``).
ARMS: dict[str, dict[str | None, dict[str, str]]] = {
    "EquivMlpPolicy": {None: {"policy": "'EquivMlpPolicy'"}},
    "MlpPolicy": {None: PLAIN},
    "augmented": {
        **{algo: {**PLAIN, "rollout_buffer_class": ROLLOUT_BUFFER} for algo in ("ppo", "a2c")},
        **{algo: {**PLAIN, "replay_buffer_class": REPLAY_BUFFER} for algo in sorted(OFF_POLICY)},
    },
    "mirror-loss": {algo: {"policy": "'MirrorLossMlpPolicy'"} for algo in ("ppo", "a2c", "sac")},
    "relaxed": {algo: {"policy": "'RelaxedEquivMlpPolicy'"} for algo in ("ppo", "a2c", "sac", "td3", "ddpg")},
}
#: The arms whose policy is equivariant to a group (``:GROUP`` chooses it)
EQUIVARIANT_ARMS = ("EquivMlpPolicy", "relaxed")
#: What an arm's ``+clock`` adds to the env (rl_zoo3's ``env_wrapper``)
GAIT_CLOCK = "sb3_equivariant.wrappers.GaitClock"


@dataclass(frozen=True)
class Arm:
    """
    One arm of a comparison, from its name ``POLICY[=WEIGHT][:GROUP][+clock[=PERIOD]][@WIDTHS]``, e.g.
    ``EquivMlpPolicy:Reacher-v5/C8``, ``EquivMlpPolicy@96x96``, ``MlpPolicy+clock``, ``relaxed=0.1+clock=1.2``.

    :param policy: One of ``ARMS``
    :param group: The group name (``""``: the env's); equivariant arms only
    :param widths: Hidden layer widths (``None``: the YAML entry's)
    :param clock: The ``GaitClock`` period in seconds, ``0`` for the default one, ``None`` for no clock
    :param weight: The relaxed arm's ``relaxed_weight`` (``None``: the default)
    """

    policy: str
    group: str = ""
    widths: tuple[int, ...] | None = None
    clock: float | None = None
    weight: float | None = None


def _number(arm: str, text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not math.isfinite(value) or value < 0:
        raise UserError(f"arm {arm!r}: {what} must be a number >= 0, not {text!r}")
    return value


def parse_arm(arm: str) -> Arm:
    """
    An arm's parts (see ``Arm``).

    :param arm: The arm
    :raises UserError: for an unknown policy, a group or weight on an arm that takes none, or malformed numbers
    """
    name, at, widths_text = arm.partition("@")
    name, plus, clock_text = name.partition("+clock")
    policy, _, group = name.partition(":")
    policy, equals, weight_text = policy.partition("=")
    if policy not in ARMS:
        raise UserError(
            f"unknown arm {arm!r}; choose among {', '.join(ARMS)}, with :GROUP ({', '.join(EQUIVARIANT_ARMS)}), "
            "+clock[=PERIOD] or @WIDTHS"
        )
    if group and policy not in EQUIVARIANT_ARMS:
        raise UserError(f"arm {arm!r}: only {' and '.join(EQUIVARIANT_ARMS)} arms take a group")
    if equals and policy != "relaxed":
        raise UserError(f"arm {arm!r}: only the relaxed arm takes a weight (relaxed=WEIGHT)")
    clock = None
    if plus:
        if clock_text and not clock_text.startswith("="):
            raise UserError(f"arm {arm!r}: write +clock or +clock=PERIOD (seconds), e.g. {policy}+clock=0.8")
        clock = _number(arm, clock_text[1:], "the clock period") if clock_text else 0.0
        if clock_text and clock == 0:
            raise UserError(f"arm {arm!r}: the clock period must be positive")
    widths = None
    if at:
        parts = widths_text.split("x")
        if not all(w.isascii() and w.isdigit() and int(w) > 0 for w in parts):
            raise UserError(f"arm {arm!r}: @WIDTHS are the hidden layers' units joined by x, e.g. {policy}@96x96")
        widths = tuple(int(w) for w in parts)
    weight = _number(arm, weight_text, "the weight") if equals else None
    return Arm(policy, group, widths, clock, weight)


def _wrappers(entry: dict) -> list:
    """The YAML entry's ``env_wrapper`` as a list."""
    wrappers = entry.get("env_wrapper")
    if wrappers is None:
        return []
    return list(wrappers) if isinstance(wrappers, list) else [wrappers]


def arm_changes(arm: str, entry: dict, algo: str) -> dict[str, str]:
    """
    What an arm changes in a YAML entry for an algorithm. An arm is one of ``ARMS``: ``EquivMlpPolicy``,
    ``MlpPolicy``, ``augmented`` (``MlpPolicy`` trained on every transition and its group images: through
    ``SymmetricRolloutBuffer`` for PPO and A2C, ``SymmetricReplayBuffer`` off-policy), ``mirror-loss``
    (``MirrorLossMlpPolicy``: PPO, A2C, SAC), ``relaxed`` (``RelaxedEquivMlpPolicy``: PPO, A2C, SAC, TD3, DDPG;
    ``relaxed=W`` for ``relaxed_weight=W``); with ``:GROUP`` for an equivariant policy with the registered group
    GROUP (e.g. ``EquivMlpPolicy:Reacher-v5/C8``), ``+clock`` for a ``GaitClock`` on the env (``+clock=PERIOD`` for
    another period; every arm's group is then the env's with the clock) and ``@WIDTHS`` for other hidden units than
    the entry's, the same for every network (e.g. ``EquivMlpPolicy@96x96``: about the parameters of a 64 x 64 plain
    network for a mirror), added to the entry's ``policy_kwargs``.

    :param arm: The arm (see ``parse_arm``)
    :param entry: The env's YAML entry
    :param algo: rl_zoo3 algorithm name
    :raises UserError: for an arm the algorithm has no form of
    """
    parsed = parse_arm(arm)
    forms = ARMS[parsed.policy]
    changes = forms.get(algo, forms.get(None))
    if changes is None:
        raise UserError(f"the {parsed.policy} arm is for {', '.join(forms)} only, not {algo}")
    changes = dict(changes)
    added: dict[str, object] = {}
    if parsed.group:
        group = parsed.group + (CLOCK_SUFFIX if parsed.clock is not None else "")
        try:
            get_group(group)
        except KeyError as error:
            raise UserError(f"arm {arm}: {error.args[0]}") from None
        added["group"] = group
    if parsed.widths:
        added["net_arch"] = list(parsed.widths)
    if parsed.weight is not None:
        added["relaxed_weight"] = parsed.weight
    if parsed.clock is not None:
        clock = {GAIT_CLOCK: {"period": parsed.clock or DEFAULT_PERIOD}}  # the default kept: it may change
        changes["env_wrapper"] = repr([*_wrappers(entry), clock])
    if added:
        kwargs = entry.get("policy_kwargs") or "dict()"
        changes["policy_kwargs"] = f"{{**{kwargs}, **{added!r}}}"
    return changes


def _group_name(arm: Arm, env_id: str) -> str:
    """The registry name of the group an arm works with: its own or the env's, with its clock."""
    return (arm.group or env_id) + (CLOCK_SUFFIX if arm.clock is not None else "")


def arm_group(arm: str, env_id: str) -> AnyGroup | None:
    """The group an arm's policy is equivariant to (``None`` for plain policies)."""
    parsed = parse_arm(arm)
    return get_group(_group_name(parsed, env_id)) if parsed.policy in EQUIVARIANT_ARMS else None


def measured_group(arm: str, env_id: str) -> str | None:
    """
    The name of the group an arm's training uses or is measured against (its policy's or its buffer's, else the
    env's); ``None`` for a plain arm on an env without a group, which has nothing to be measured against.
    """
    parsed = parse_arm(arm)
    name = _group_name(parsed, env_id)
    if parsed.policy != "MlpPolicy":
        return name
    try:
        get_group(name)
    except KeyError:
        return None
    return name


def check_arm_groups(arms: list[str], env_id: str) -> None:
    """
    ``UserError`` for an arm whose group is unknown or does not fit the env's spaces (with the arm's clock), so that
    it is refused before anything is created. Plain arms need no group.

    :param arms: The arms
    :param env_id: The env id
    """
    for arm in arms:
        parsed = parse_arm(arm)
        if parsed.policy == "MlpPolicy":
            continue
        name = _group_name(parsed, env_id)
        try:
            group = get_group(name)
        except KeyError:
            raise UserError(
                f"arm {arm} needs a symmetry group, and none is registered as '{name}' (see "
                "sb3_equivariant.list_groups()): use a plain arm (MlpPolicy) or register one"
            ) from None
        if isinstance(group, RotationSpec) and parsed.policy != "EquivMlpPolicy":
            raise UserError(
                f"arm {arm}: '{name}' is the continuous rotation group {group.group_name}, which only EquivMlpPolicy "
                "arms take; use a finite group (such as 'Reacher-v5/C4') for this arm"
            )
        env = gym.make(env_id)
        try:
            env = GaitClock(env) if parsed.clock is not None else env
            group.check_spaces(env.observation_space, env.action_space)
        except ValueError as error:
            raise UserError(f"arm {arm}: {error}") from None
        finally:
            env.close()


def default_conf(algo: str) -> Path:
    """The package's YAML file for an algorithm (``UserError`` naming those there are if it has none)."""
    conf = package_file(f"{algo}.yml")
    if not conf.is_file():
        known = sorted(p.stem for p in conf.parent.glob("*.yml") if p.stem != "dt")
        raise UserError(f"the package has no YAML file for {algo!r} (it has {', '.join(known)}); pass one with --conf")
    return conf


def check_env(env_id: str) -> None:
    """``UserError`` for an env that gymnasium cannot make here: unknown, or a dependency missing (Box2D)."""
    try:
        gym.make(env_id).close()
    except gym.error.DependencyNotInstalled as error:
        raise MissingExtra(f"{env_id} needs a package that is not installed ({error}); for Box2D envs: pip install "
                           '"sb3-equivariant[box2d]"') from None  # fmt: skip
    except gym.error.Error as error:
        raise UserError(f"gymnasium cannot make {env_id!r}: {error}") from None


def yaml_entry(conf: Path, env_id: str) -> dict:
    """
    One env's entry of an rl-zoo YAML file.

    :param conf: The YAML file
    :param env_id: The env id
    """
    conf = Path(conf)
    if not conf.is_file():
        raise FileNotFoundError(f"no YAML file {conf}")
    entries = yaml.safe_load(conf.read_text()) or {}
    if env_id not in entries:
        raise UserError(f"{conf} has no entry for {env_id}; it has {', '.join(entries) or 'none'}")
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


def parse_hyperparams(hyperparams: list[str] | None) -> dict[str, str]:
    """rl_zoo3's ``--hyperparams key:value ...`` as a dict of the (unevaluated) values."""
    pairs = [text.partition(":") for text in hyperparams or []]
    bad = [key + sep + value for key, sep, value in pairs if not sep or not key]
    if bad:
        raise UserError(f"hyperparams must be key:value (as rl_zoo3's --hyperparams), not {', '.join(bad)}")
    return {key: value for key, _, value in pairs}


def changed_entry(entry: dict, overrides: dict[str, str]) -> dict:
    """The YAML entry with rl_zoo3 ``--hyperparams`` overrides, literals (``n_envs:4``) read as Python values."""
    changed = dict(entry)
    for key, value in overrides.items():
        try:
            changed[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):  # an expression rl_zoo3 evaluates, e.g. dict(net_arch=[32])
            changed[key] = value
    return changed


def prepare(
    algo: str,
    env_id: str,
    *,
    conf: Path | None,
    hyperparams: list[str] | None,
    seeds: int,
    seed: int,
    timesteps: int,
    jobs: int,
    eval_freq: int,
    eval_episodes: int,
) -> tuple[Path, dict[str, str], dict]:
    """
    What every rl_zoo3 comparison checks before it creates anything: its numbers, the YAML file, the user's
    ``-params`` overrides and the env; ``UserError`` naming what is wrong.

    :return: The YAML file, the overrides, and the env's entry with them
    """
    require_positive(seeds=seeds, timesteps=timesteps, jobs=jobs, eval_freq=eval_freq, eval_episodes=eval_episodes)
    require_non_negative(seed=seed)
    if seed + seeds > 2**32:
        raise UserError(f"seeds go up to {seed + seeds - 1}, but a seed must be below 2**32 = {2**32} (numpy's limit)")
    if eval_freq > timesteps:
        raise UserError(f"eval_freq {eval_freq} is larger than the budget of {timesteps} timesteps: no evaluation would run")
    conf = Path(conf) if conf is not None else default_conf(algo)
    overrides = parse_hyperparams(hyperparams)
    entry = changed_entry(yaml_entry(conf, env_id), overrides)
    check_env(env_id)
    return conf, overrides, entry


def zoo_settings(command_name: str, algo: str, env_id: str, entry: dict, arms: list[str], **settings) -> dict:
    """
    The settings a comparison's folder keeps: what is shared, and per arm its YAML changes for ``algo`` and group
    matrices.
    """

    def record(group: AnyGroup | None) -> dict | None:
        return None if group is None else group.to_record()

    return {
        "command": command_name,
        "algo": algo,
        "env": env_id,
        **settings,
        "yaml_entry": entry,
        "group": record(get_group(env_id)) if env_id in list_groups() else None,
        "version": sb3_equivariant.__version__,
        "arms": {arm: {"changes": arm_changes(arm, entry, algo), "group": record(arm_group(arm, env_id))} for arm in arms},
    }


def _rotates(group: AnyGroup) -> bool:
    """Whether a group is SO(2), O(2) or a C_N subgroup of SO(2): its policies' error at other angles is measured."""
    return isinstance(group, RotationSpec) or group.rotation_generator is not None


def command(
    run: Run,
    *,
    algo: str,
    env_id: str,
    conf: Path,
    entry: dict,
    timesteps: int,
    eval_freq: int,
    eval_episodes: int,
    threshold: float | None,
    extra: dict[str, str] | None = None,
    overrides: dict[str, str] | None = None,
) -> list[str]:
    """
    The training command line of one run, rl_zoo3.train's arguments to ``sb3_equivariant.experiments.zoo_train``:
    ``conf``'s entry with the user's ``overrides`` (``entry`` is the two combined, see ``prepare``), the arm's changes
    for ``algo``, our callbacks and ``extra``. For an env whose group is a subgroup of SO(2) (Reacher), the
    equivariance callback also logs the off-grid error.
    """
    equivariance = {"eval_freq": eval_freq, "log_path": str(run.dir / "equivariance.csv")}
    if env_id in list_groups() and _rotates(get_group(env_id)):
        equivariance["off_grid"] = True
    returns = {"threshold": threshold, "log_path": str(run.dir / "episodes.csv")}
    callbacks = [{"sb3_equivariant.callbacks.CumulativeReturnCallback": returns}]
    if measured_group(run.arm, env_id) is not None:  # a plain arm on an env without a group has nothing to measure
        callbacks.insert(0, {"sb3_equivariant.callbacks.EquivarianceCallback": equivariance})
    changes = {**(overrides or {}), **arm_changes(run.arm, entry, algo), **(extra or {}), "callback": repr(callbacks)}
    arguments = [f"{key}:{value}" for key, value in changes.items()]
    return [
        sys.executable, "-m", "sb3_equivariant.experiments.zoo_train", "--algo", algo, "--env", env_id,
        "--gym-packages", "sb3_equivariant", "-conf", str(conf), "-n", str(timesteps), "--seed", str(run.seed),
        "--eval-freq", str(eval_freq), "--eval-episodes", str(eval_episodes), "--n-eval-envs", "1", "--num-threads", "1",
        "-f", str(run.dir / "zoo"), "--verbose", "0", "--hyperparams", *arguments,
    ]  # fmt: skip


def zoo_folder(run: Run, algo: str, env_id: str) -> Path:
    """
    Where rl_zoo3 saves a run: experiment 1 of ``run.dir/zoo`` (the runner clears a run's folder before it starts, so
    no other experiment can be there). rl_zoo3 names it after the env id with ``/`` replaced by ``-``.
    """
    return run.dir / "zoo" / algo / f"{env_id.replace('/', '-')}_1"


def read_csv(path: Path) -> dict[str, list[float]]:
    """A CSV of numbers as columns (empty if the file is missing)."""
    if not path.exists():
        return {}
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return {key: [float(row[key]) for row in rows] for key in (rows[0] if rows else {})}


def zoo_result(run: Run, algo: str, env_id: str) -> dict:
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
    return {
        "arm": run.arm,
        "seed": run.seed,
        "timesteps": trained,
        "eval_timesteps": evaluations["timesteps"].tolist(),
        "eval_returns": evaluations["results"].mean(axis=1).tolist(),
        "episodes": read_csv(run.dir / "episodes.csv"),
        "equivariance": read_csv(run.dir / "equivariance.csv"),
    }


def evaluation_step(eval_freq: int, n_envs: int) -> int:
    """The timesteps between two of rl_zoo3's evaluations: it evaluates every ``eval_freq // n_envs`` vectorised steps."""
    return max(eval_freq // n_envs, 1) * n_envs


def zoo_incomplete(result: dict, timesteps: int, step: int) -> str | None:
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


def zoo_spec(algo: str, env_id: str, timesteps: int, eval_freq: int, n_envs: int, command_for, read=None,
             numbers: tuple[str, ...] = ()) -> RunSpec:  # fmt: skip
    """
    rl_zoo3 runs for the runner.

    :param algo: rl_zoo3 algorithm name
    :param env_id: Env id
    :param timesteps: Budget per run
    :param eval_freq: ``--eval-freq`` of each run
    :param n_envs: Parallel envs of the YAML entry (rl_zoo3 divides ``eval_freq`` by it)
    :param command_for: Run to its command line
    :param read: Run to its result (default: ``zoo_result``)
    :param numbers: Keys of further numbers a result must hold
    """
    step = evaluation_step(eval_freq, n_envs)

    def incomplete(result: dict) -> str | None:
        damaged = [key for key in numbers if isinstance(result.get(key), bool) or not isinstance(result.get(key), float | int)]
        return f"{damaged[0]} is missing or not a number" if damaged else zoo_incomplete(result, timesteps, step)

    return RunSpec(
        command=command_for,
        read=read or (lambda run: zoo_result(run, algo, env_id)),
        incomplete=incomplete,
        progress=lambda run: last_timestep(run.dir / "episodes.csv"),
        budget=timesteps,
        models=MODELS,
    )

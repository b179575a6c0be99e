"""
sb3-equivariant: train (a thin rl_zoo3 wrapper), compare arms over seeds, test mirrored-side generalisation;
offline: collect Minari datasets, train, evaluate and compare (equivariant) Decision Transformers.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

from sb3_equivariant.algorithms import EXPORT_FORMATS, exported_algorithms, yaml_algorithms
from sb3_equivariant.errors import IncompleteResults, Interrupted, UserError, interrupts_raise
from sb3_equivariant.experiments.arms import ARMS, Arm, arms_help, parse_arm
from sb3_equivariant.experiments.entries import default_conf, parse_hyperparams
from sb3_equivariant.extras import COMMANDS, env_packages, import_env_package, require_extras

if TYPE_CHECKING:
    from sb3_equivariant.experiments.zoo import ZooSettings
    from sb3_equivariant.offline.config import DTChanges


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def _integer(text: str) -> int:
    """An integer, also written as a float (``1e5``)."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not value.is_integer():
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer")
    return int(value)


def positive_int(text: str) -> int:
    value = _integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text} is not a positive integer")
    return value


def non_negative_int(text: str) -> int:
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text} is negative")
    return value


def finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def existing_file(text: str) -> Path:
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"no file {text}")
    return path


def arm_list(text: str) -> list[Arm]:
    names = [a.strip() for a in text.split(",") if a.strip()]
    if not names:
        raise argparse.ArgumentTypeError(
            f"{text!r} names no arm; give a comma-separated list such as EquivMlpPolicy,MlpPolicy"
        )
    try:
        arms = [parse_arm(name) for name in names]
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    if len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"{text!r} names an arm twice")
    return arms


def ray_address(text: str) -> str:
    from sb3_equivariant.experiments.ray_backend import check_address

    try:
        return check_address(text)
    except UserError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def dt_setting(key: str, kind: type):
    """The argparse type of a DT setting: parsed as ``kind`` and checked against the setting's limits."""
    from sb3_equivariant.offline.config import check_setting

    def parse(text: str):
        try:
            return check_setting(key, kind(text))
        except ValueError as error:
            message = str(error) if isinstance(error, UserError) else f"{text!r} is not {kind.__name__}"
            raise argparse.ArgumentTypeError(message) from None

    parse.__name__ = key
    return parse


def hyperparameter(text: str) -> str:
    try:
        parse_hyperparams([text])
    except UserError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


def train(argv: list[str]) -> None:
    """
    rl_zoo3's ``train`` with the package's YAML keys (``sb3_equivariant.experiments.zoo_train``), the plugin imported,
    the package's YAML file by default and the progress bar on.
    """
    known = argparse.ArgumentParser(add_help=False)
    known.add_argument("--algo", default="ppo")
    known.add_argument("--env", default="")
    known.add_argument("-conf", "--conf-file", dest="conf", default=None)
    known.add_argument("--gym-packages", nargs="*", default=None)
    known.add_argument("-P", "--progress", action="store_true")
    found, _ = known.parse_known_args(argv)
    args = list(argv)
    if found.gym_packages is None:
        args += ["--gym-packages", *env_packages(found.env)]
    for package in found.gym_packages or env_packages(found.env)[1:]:
        import_env_package(package)  # before rl_zoo3 does, quietly
    if found.conf is None:
        args += ["-conf", str(default_conf(found.algo))]
    if not found.progress:
        args.append("--progress")
    from sb3_equivariant.experiments.zoo_train import main as zoo_train

    if {"-h", "--help"} & set(argv):
        print(TRAIN_HELP.format(algos=", ".join(yaml_algorithms())) + "\n")
    zoo_train(args, prog="sb3-equivariant train")


#: What the help of the commands that train through rl_zoo3 says of their YAML values
TRUSTED = """\
-params / --hyperparams values and the YAML file are Python expressions, evaluated in every run's process (and on
every Ray worker with --ray): give trusted input only."""

#: What ``train --help`` says before rl_zoo3's options
TRAIN_HELP = """\
sb3-equivariant train: rl_zoo3's train (all its options below), with the package's YAML keys (rollout_buffer_class,
symmetric normalisation), EquivMlpPolicy, RelaxedEquivMlpPolicy and MirrorLossMlpPolicy registered, and defaults:
  -conf             the package's YAML file for --algo; it has one for {algos}
                    (any other algorithm needs -conf)
  --gym-packages    sb3_equivariant (and gymnasium_robotics for its maze envs)
  --progress        on
-params / --hyperparams values and YAML files are Python expressions, evaluated in the training process: give
trusted input only."""


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Every option that takes a value shows its default (unless its help says it); descriptions as written."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "(default" in text or action.nargs == 0 or action.default in (None, argparse.SUPPRESS) or action.required:
            return text
        default = ",".join(action.default) if isinstance(action.default, list) else action.default
        return f"{text} (default: {default})"


DESCRIPTION = """\
Exactly equivariant policies for Stable-Baselines3: train with rl_zoo3 (train), compare arms over seeds (compare),
test mirrored-side generalisation (generalize); offline, record Minari datasets from SB3 agents (collect) and train,
evaluate and compare standard and equivariant Decision Transformers (dt-train, dt-eval, dt-compare); export a
model's actor to ONNX or TorchScript (export).
`sb3-equivariant COMMAND --help` describes each command."""


def add_conf(p: argparse.ArgumentParser, help_text: str) -> None:
    """``-conf/--conf-file/--conf``: a YAML file instead of the package's."""
    p.add_argument("-conf", "--conf-file", "--conf", dest="conf", type=existing_file, default=None, help=help_text)


def add_out(p: argparse.ArgumentParser, help_text: str) -> None:
    """``-f/--log-folder/--out``: where the results go."""
    p.add_argument("-f", "--log-folder", "--out", dest="out", type=Path, default=None, help=help_text)


def add_run_options(p: argparse.ArgumentParser, seeds: int, out: str) -> None:
    """What every comparison takes: seeds, first seed, jobs, output folder, --overwrite."""
    p.add_argument("--seeds", type=positive_int, default=seeds, help="seeds per arm")
    p.add_argument("--seed", type=non_negative_int, default=0, help="first seed: the runs use seed, seed + 1, ...")
    p.add_argument(
        "--jobs",
        type=positive_int,
        default=2,
        help="runs at a time (one process and one torch thread each; with --ray, tasks in flight: the cluster's CPUs)",
    )
    add_out(p, f"results folder: missing, empty, or one this command made, to resume (default: {out})")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="delete what the comparison wrote into the results folder first (never other files) instead of resuming",
    )
    p.add_argument(
        "--ray",
        metavar="ADDRESS",
        type=ray_address,
        default=None,
        help="run each run as a Ray task of one CPU: auto (this machine's cluster, or RAY_ADDRESS), HOST:PORT of a head "
        "node, ray://HOST:PORT (Ray client), or local (a new instance on 127.0.0.1); the runs' files come back into the "
        "results folder (default: local child processes)",
    )
    p.add_argument(
        "--ray-keep-models",
        action="store_true",
        help="with --ray, also ship back the models the results are not read from (rl_zoo3's best model and "
        "checkpoints, dt-train's model.pt)",
    )


def add_zoo_options(p: argparse.ArgumentParser, eval_freq: str, eval_episodes: int, what: str) -> None:
    """The rl_zoo3 side of compare and generalize, with rl_zoo3's spellings."""
    p.add_argument(
        "--algo",
        default="ppo",
        help=f"rl_zoo3 algorithm (the package has a YAML file for {', '.join(yaml_algorithms())}; any other needs --conf)",
    )
    p.add_argument("--env", default="CartPole-v1", help="Gymnasium env id with an entry in the YAML file")
    p.add_argument(
        "-n",
        "--n-timesteps",
        "--timesteps",
        dest="timesteps",
        type=positive_int,
        default=50_000,
        help="training budget per run",
    )
    add_conf(p, "rl-zoo YAML file (default: the package's for --algo)")
    p.add_argument(
        "-params",
        "--hyperparams",
        nargs="+",
        type=hyperparameter,
        default=None,
        help="changes to the YAML entry, as rl_zoo3's key:value (e.g. n_envs:4 'policy_kwargs:dict(net_arch=[32])')",
    )
    p.add_argument(
        "--eval-freq",
        type=positive_int,
        default=None,
        help=f"timesteps between deterministic evaluations (default: {eval_freq})",
    )
    p.add_argument("--eval-episodes", type=positive_int, default=eval_episodes, help=what)


def build_parser() -> Parser:
    from sb3_equivariant import __version__

    parser = Parser(prog="sb3-equivariant", description=DESCRIPTION, formatter_class=HelpFormatter)
    parser.add_argument("--version", action="version", version=f"sb3-equivariant {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser, metavar="COMMAND")

    def command(name: str, help_text: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=help_text, description=help_text, formatter_class=HelpFormatter)

    command(
        "train",
        "rl_zoo3's train with the plugin imported, the package's YAML file and its YAML keys (symmetric normalize, "
        "rollout_buffer_class; takes rl_zoo3's options)",
    )
    p = command("compare", f"train arms ({', '.join(ARMS)}) over seeds with rl_zoo3 and compare them")
    p.set_defaults(func=run_compare)
    p.epilog = TRUSTED
    add_zoo_options(p, "timesteps / 20", 10, "episodes per evaluation")
    add_run_options(p, 3, "results/compare-ALGO-ENV")
    p.add_argument(
        "--policies",
        type=arm_list,
        default=["EquivMlpPolicy", "MlpPolicy"],
        help=f"comma-separated arms: {arms_help()}; any arm with +clock[=PERIOD] for a gait clock on the env (e.g. "
        "MlpPolicy+clock) and @WIDTHS for other hidden units than the YAML entry's (e.g. EquivMlpPolicy@96x96); the "
        "first arm's timesteps to threshold are divided by each other's",
    )
    p.add_argument(
        "--threshold",
        type=finite_float,
        default=None,
        help="evaluation return for the timesteps-to-threshold table (default: the YAML entry's)",
    )
    p = command("generalize", "train on initial states of one side of the mirror, evaluate on both sides")
    p.set_defaults(func=run_generalize)
    p.epilog = TRUSTED
    add_zoo_options(p, "timesteps / 10", 20, "episodes of the final evaluation on each side")
    add_run_options(p, 3, "results/generalize-ALGO-ENV")
    p.add_argument(
        "--coordinate",
        type=non_negative_int,
        default=None,
        help="observation coordinate whose sign decides the side (default: the first one the mirror negates)",
    )
    add_offline_parsers(command)
    _add_export_parser(command)
    for name, p in sub.choices.items():
        if name != "train":
            p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show the traceback of an error")
    return parser


def _add_export_parser(command) -> None:
    p = command(
        "export",
        "export the deterministic actor of a saved SB3 model to ONNX or TorchScript, checked against its predict (the "
        "model is read with SB3's load, which unpickles parts of it: give trusted files only)",
    )
    p.set_defaults(func=run_export)
    p.add_argument("model", metavar="MODEL", type=Path, help="the saved model (.zip)")
    p.add_argument("--algo", required=True, choices=exported_algorithms(), help="the algorithm it was trained with")
    p.add_argument("--format", required=True, choices=EXPORT_FORMATS, help="onnx (needs the export extra) or torchscript")
    p.add_argument(
        "--out",
        metavar="PATH",
        type=Path,
        default=None,
        help="file to write (default: beside the model, MODEL.onnx or MODEL.pt)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing file at the output path")


def _dt_options() -> dict[str, type]:
    """dt-train settings settable on the command line (default: hyperparams/dt.yml, then the original DT's): every
    non-flag entry of ``DEFAULTS``, typed like its default (``None`` defaults are floats)."""
    from sb3_equivariant.offline.config import DEFAULTS

    return {k: float if v is None else type(v) for k, v in DEFAULTS.items() if not isinstance(v, bool)}


def add_offline_parsers(command) -> None:
    """The parsers of the offline commands: ``collect``, ``dt-train``, ``dt-compare`` and ``dt-eval``."""
    _add_collect_parser(command)
    _add_dt_parsers(command)


def _add_collect_parser(command) -> None:
    from sb3_equivariant.offline.config import QUALITIES

    p = command("collect", "record SB3 agents' episodes into a local Minari dataset")
    p.set_defaults(func=run_collect)
    p.add_argument("--env", required=True, help="Gymnasium env id with a collect entry in dt.yml")
    p.add_argument("--algo", required=True, help="rl_zoo3 algorithm of the agents (e.g. td3, ppo)")
    p.add_argument("--quality", required=True, choices=QUALITIES, help="whose episodes: expert, medium, random, or half each")
    p.add_argument("--episodes", type=positive_int, required=True, help="episodes in the dataset")
    p.add_argument("--name", required=True, help="Minari dataset id, (namespace/)name-vN")
    p.add_argument(
        "--model",
        type=existing_file,
        default=None,
        help="agent to record (medium-expert: the medium one) instead of training one",
    )
    p.add_argument("--expert-model", type=existing_file, default=None, help="expert for ref_max_score instead of training one")
    p.add_argument("--seed", type=non_negative_int, default=0, help="seed of training and of the recorded resets")
    p.add_argument("--policy", default="MlpPolicy", help="policy of trained agents")
    p.add_argument("--ref-episodes", type=positive_int, default=20, help="episodes for ref_min_score / ref_max_score")
    p.add_argument("--save-agents", type=Path, default=None, help="folder for the trained agents (expert.zip, medium.zip)")
    add_conf(p, "DT YAML file with the collect settings (default: the package's dt.yml)")
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads (1 is fastest for these small networks)")
    p.add_argument("--medium-timesteps", type=positive_int, default=None, help="medium agent's budget (default: dt.yml's)")
    p.add_argument(
        "--allow-below-threshold", action="store_true", help="write the dataset even if the expert misses dt.yml's threshold"
    )


#: The help of the offline commands' ``--env``
ENV_HELP = (
    "Gymnasium env id to evaluate in; MODULE:ID imports MODULE first (default: {source} env id, which must be "
    "registered: an id read from a file never imports a module)"
)


def _add_dt_parsers(command) -> None:
    from sb3_equivariant.offline.config import DEFAULTS, HELP, MODELS

    parsers = {}
    for name, help_text in (
        ("dt-train", "train a (equivariant) Decision Transformer on a local Minari dataset"),
        ("dt-compare", "train dt and equiv-dt over seeds and compare them"),
    ):
        p = parsers[name] = command(name, help_text)
        p.add_argument("--dataset", required=True, help="local Minari dataset id")
        p.add_argument("--env", default=None, help=ENV_HELP.format(source="the dataset's"))
        p.add_argument("--steps", type=positive_int, default=10_000, help="gradient steps per run")
        add_conf(p, "DT YAML file (default: the package's dt.yml)")
        p.add_argument("--timestep-embedding", action="store_true", default=None, help=HELP["timestep_embedding"])
        for key, kind in _dt_options().items():
            default = "the env's dt.yml entry, else " + ("none" if DEFAULTS[key] is None else str(DEFAULTS[key]))
            p.add_argument(
                f"--{key.replace('_', '-')}",
                type=dt_setting(key, kind),
                default=None,
                help=f"{HELP[key]} (default: {default})",
            )
    p = parsers["dt-train"]
    p.set_defaults(func=run_dt_train)
    add_out(p, "output folder: missing, empty or one dt-train made (default: results/dt-DATASET-MODEL-seedSEED)")
    p.add_argument("--overwrite", action="store_true", help="replace what dt-train wrote into the output folder before")
    p.add_argument("--model", default="equiv-dt", choices=MODELS, help="dt (standard) or equiv-dt (the env's group)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="seed of initialisation, batches and evaluation resets")
    p.add_argument("--threads", type=positive_int, default=None, help="torch threads (default: torch's)")
    p = parsers["dt-compare"]
    p.set_defaults(func=run_dt_compare)
    add_run_options(p, 5, "results/dt-compare-DATASET")
    p.add_argument("--models", default=",".join(MODELS), help="comma-separated models among dt, equiv-dt")
    p = command("dt-eval", "evaluate a Decision Transformer checkpoint by returns-to-go-conditioned rollouts")
    p.set_defaults(func=run_dt_eval)
    p.add_argument("--checkpoint", type=existing_file, required=True, help="model.pt written by dt-train")
    p.add_argument("--env", default=None, help=ENV_HELP.format(source="the checkpoint's"))
    p.add_argument("--eval-episodes", type=positive_int, default=10, help="episodes")
    p.add_argument(
        "--target-return", type=finite_float, default=None, help="return to condition on (default: the checkpoint's)"
    )
    p.add_argument("--seed", type=non_negative_int, default=0, help="seed of the first reset")


def backend(args: argparse.Namespace):
    """The runner's backend of ``--ray`` (``None``: local child processes)."""
    if args.ray is None:
        return None
    from sb3_equivariant.experiments.ray_backend import RayBackend

    return RayBackend(args.ray, args.ray_keep_models)


def zoo_settings(args: argparse.Namespace) -> ZooSettings:
    """The settings ``compare`` and ``generalize`` share (``ZooSettings``), checked."""
    from sb3_equivariant.experiments.zoo import ZooSettings

    return ZooSettings(
        algo=args.algo,
        env_id=args.env,
        seeds=args.seeds,
        timesteps=args.timesteps,
        jobs=args.jobs,
        eval_episodes=args.eval_episodes,
        seed=args.seed,
        eval_freq=args.eval_freq,
        conf=args.conf,
        hyperparams=tuple(args.hyperparams or ()),
    )


def _out(args: argparse.Namespace, default: str) -> Path:
    return args.out or Path("results") / default


def run_compare(args: argparse.Namespace) -> None:
    from sb3_equivariant.experiments.compare import compare_runs

    out, runs_on = _out(args, f"compare-{args.algo}-{args.env}"), backend(args)
    compare_runs(zoo_settings(args), args.policies, out, threshold=args.threshold, overwrite=args.overwrite, backend=runs_on)
    print(f"results in {out}")


def run_generalize(args: argparse.Namespace) -> None:
    from sb3_equivariant.experiments.generalize import generalize_runs

    out, runs_on = _out(args, f"generalize-{args.algo}-{args.env}"), backend(args)
    generalize_runs(zoo_settings(args), out, coordinate=args.coordinate, overwrite=args.overwrite, backend=runs_on)
    print(f"results in {out}")


def run_collect(args: argparse.Namespace) -> None:
    import torch as th

    from sb3_equivariant.offline.collect import CollectSettings, collect_dataset

    th.set_num_threads(args.threads)
    settings = CollectSettings(
        args.env,
        args.algo,
        args.quality,
        args.episodes,
        args.name,
        model=args.model,
        expert_model=args.expert_model,
        seed=args.seed,
        policy=args.policy,
        ref_episodes=args.ref_episodes,
        save_agents=args.save_agents,
        conf=args.conf,
        medium_timesteps=args.medium_timesteps,
        allow_below_threshold=args.allow_below_threshold,
    )
    collect_dataset(settings)


def run_export(args: argparse.Namespace) -> None:
    from sb3_equivariant.export import describe, export_model

    path, errors = export_model(args.model, args.algo, export_format=args.format, out=args.out, overwrite=args.overwrite)
    print(describe(path, export_format=args.format, errors=errors))


def run_dt_eval(args: argparse.Namespace) -> None:
    from sb3_equivariant.offline.train import dt_eval

    dt_eval(args.checkpoint, episodes=args.eval_episodes, target_return=args.target_return, seed=args.seed, env=args.env)


def _dt_changes(args: argparse.Namespace) -> DTChanges:
    """The Decision Transformer settings given on the command line, as ``DTChanges`` (the others: the dt.yml entry's)."""
    from sb3_equivariant.offline.config import DTChanges

    return DTChanges({key: getattr(args, key) for key in [*_dt_options(), "timestep_embedding"]})


def run_dt_train(args: argparse.Namespace) -> None:
    import torch as th

    from sb3_equivariant.offline.train import dt_train

    if args.threads is not None:
        th.set_num_threads(args.threads)
    out = _out(args, f"dt-{args.dataset.replace('/', '-')}-{args.model}-seed{args.seed}")
    dt_train(
        args.dataset,
        args.model,
        args.steps,
        args.seed,
        out,
        conf=args.conf,
        overwrite=args.overwrite,
        env=args.env,
        changes=_dt_changes(args),
    )
    print(f"results in {out}")


def run_dt_compare(args: argparse.Namespace) -> None:
    from sb3_equivariant.offline.compare import dt_compare

    out = _out(args, f"dt-compare-{args.dataset.replace('/', '-')}")
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    dt_compare(
        args.dataset,
        args.seeds,
        args.steps,
        args.jobs,
        out,
        models=models,
        conf=args.conf,
        overwrite=args.overwrite,
        seed=args.seed,
        backend=backend(args),
        env=args.env,
        changes=_dt_changes(args),
    )
    print(f"results in {out}")


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split()) or type(error).__name__


def main(argv: list[str] | None = None) -> None:
    """
    The ``sb3-equivariant`` command. A user error ends in one line on stderr and exit code 2; failed runs in exit
    code 1 (after the summary); SIGINT and SIGTERM stop everything cleanly with 130 and 143. ``--debug`` shows the
    traceback instead.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["train"]:
        try:
            require_extras("sb3-equivariant train", *COMMANDS["train"])
            train(argv[1:])  # rl_zoo3 handles its own Ctrl-C (it saves the model)
        except UserError as error:
            print(f"sb3-equivariant train: error: {_one_line(error)}", file=sys.stderr)
            raise SystemExit(2) from None
        return
    if argv[:1] and argv[0] in COMMANDS and not {"-h", "--help"} & set(argv):
        try:  # a missing extra is said before any argument is asked for
            require_extras(f"sb3-equivariant {argv[0]}", *COMMANDS[argv[0]])
        except UserError as error:
            print(f"sb3-equivariant {argv[0]}: error: {_one_line(error)}", file=sys.stderr)
            raise SystemExit(2) from None
    parser = build_parser()
    args = parser.parse_args(argv)
    name = f"sb3-equivariant {args.command}"
    try:
        require_extras(name, *COMMANDS[args.command])
        if getattr(args, "ray", None) is not None:
            require_extras(f"{name} --ray", "ray")
        with interrupts_raise():
            args.func(args)
    except Interrupted as interrupt:
        print(f"{name}: stopped by {signal.Signals(interrupt.signum).name}", file=sys.stderr)
        raise SystemExit(interrupt.exit_code) from None
    except Exception as error:
        if args.debug:
            raise
        if isinstance(error, IncompleteResults):
            print(f"{name}: {_one_line(error)}", file=sys.stderr)
            raise SystemExit(1) from None
        if isinstance(error, (UserError, FileNotFoundError, FileExistsError)):  # bad input; any other error is a fault
            print(f"{name}: error: {_one_line(error)}", file=sys.stderr)
            raise SystemExit(2) from None
        print(f"{name}: error: {type(error).__name__}: {_one_line(error)} (--debug shows the traceback)", file=sys.stderr)
        raise SystemExit(1) from None


if __name__ == "__main__":
    main()

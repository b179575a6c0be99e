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

from sb3_equivariant.errors import IncompleteResults, Interrupted, UserError, interrupts_raise
from sb3_equivariant.experiments.zoo import ARMS, default_conf


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr and exit code 2."""

    def error(self, message: str) -> None:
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


def arm_list(text: str) -> list[str]:
    arms = [a.strip() for a in text.split(",") if a.strip()]
    if not arms:
        raise argparse.ArgumentTypeError(
            f"{text!r} names no arm; give a comma-separated list such as EquivMlpPolicy,MlpPolicy"
        )
    for arm in arms:
        if arm.partition(":")[0] not in ARMS:
            raise argparse.ArgumentTypeError(f"unknown arm {arm!r}; choose among {', '.join(ARMS)}, or EquivMlpPolicy:GROUP")
    if len(set(arms)) != len(arms):
        raise argparse.ArgumentTypeError(f"{text!r} names an arm twice")
    return arms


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


def train(argv: list[str]) -> None:
    """rl_zoo3's ``train`` with the plugin imported, the package's YAML file by default and the progress bar on."""
    from rl_zoo3.train import train as zoo_train

    args = [part for arg in argv for part in (arg.split("=", 1) if arg.startswith("--") and "=" in arg else [arg])]
    if "--gym-packages" not in args:
        args += ["--gym-packages", "sb3_equivariant"]
    if not {"-conf", "--conf-file"} & set(args):
        algo = args[args.index("--algo") + 1] if "--algo" in args[:-1] else "ppo"
        conf = default_conf(algo)
        if not conf.is_file():
            known = ", ".join(sorted(p.stem for p in conf.parent.glob("*.yml") if p.stem != "dt"))
            print(
                f"sb3-equivariant train: error: the package has no YAML file for {algo} (it has {known}); pass -conf FILE",
                file=sys.stderr,
            )
            raise SystemExit(2)
        args += ["-conf", str(conf)]
    if not {"-P", "--progress"} & set(args):
        args.append("--progress")
    sys.argv = ["sb3-equivariant train", *args]
    zoo_train()


def build_parser() -> Parser:
    parser = Parser(prog="sb3-equivariant", description=__doc__)
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    sub.add_parser("train", help="rl_zoo3 train with the plugin and the package's YAML files (rl_zoo3's arguments)")
    for name, help_text in (
        ("compare", "train arms over seeds and aggregate"),
        ("generalize", "train on one side, test both"),
    ):
        p = sub.add_parser(name, help=help_text)
        p.add_argument("--algo", default="ppo")
        p.add_argument("--env", default="CartPole-v1")
        p.add_argument("--seeds", type=positive_int, default=3)
        p.add_argument("--timesteps", type=positive_int, default=50_000)
        p.add_argument("--jobs", type=positive_int, default=2)
        p.add_argument("--conf", type=existing_file, default=None, help="rl-zoo YAML file (default: the package's)")
        p.add_argument("--out", type=Path, default=None, help="results folder (default: results/<command>-<algo>-<env>)")
    compare_parser = sub.choices["compare"]
    compare_parser.add_argument(
        "--policies",
        type=arm_list,
        default=["EquivMlpPolicy", "MlpPolicy"],
        help=f"arms among {', '.join(ARMS)}, or EquivMlpPolicy:GROUP for a registered group (e.g. "
        "EquivMlpPolicy:Reacher-v5/C8); the first arm's timesteps to threshold are divided by each other's",
    )
    compare_parser.add_argument("--eval-freq", type=positive_int, default=None, help="default: timesteps / 20")
    compare_parser.add_argument("--eval-episodes", type=positive_int, default=10)
    compare_parser.add_argument("--threshold", type=finite_float, default=None, help="default: the YAML's threshold")
    generalize_parser = sub.choices["generalize"]
    generalize_parser.add_argument(
        "--coordinate", type=non_negative_int, default=None, help="observation coordinate deciding the side"
    )
    generalize_parser.add_argument("--episodes", type=positive_int, default=20)
    add_offline_parsers(sub)
    for name in ("compare", "generalize", "dt-compare"):
        sub.choices[name].add_argument(
            "--overwrite", action="store_true", help="delete the runs in --out first (default: resume them)"
        )
    for name, p in sub.choices.items():
        if name != "train":
            p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show the traceback of an error")
    return parser


OFFLINE = ("collect", "dt-train", "dt-eval", "dt-compare")


def _dt_options() -> dict[str, type]:
    """dt-train settings settable on the command line (default: hyperparams/dt.yml, then the original DT's): every
    non-flag entry of ``DEFAULTS``, typed like its default (``None`` defaults are floats)."""
    from sb3_equivariant.offline.config import DEFAULTS

    return {k: float if v is None else type(v) for k, v in DEFAULTS.items() if not isinstance(v, bool)}


def add_offline_parsers(sub) -> None:
    from sb3_equivariant.offline.collect import QUALITIES
    from sb3_equivariant.offline.train import MODELS

    p = sub.add_parser("collect", help="record SB3 agents' episodes into a local Minari dataset")
    p.add_argument("--env", required=True)
    p.add_argument("--algo", required=True, help="rl_zoo3 algorithm of the agents (e.g. td3, ppo)")
    p.add_argument("--quality", required=True, choices=QUALITIES)
    p.add_argument("--episodes", type=positive_int, required=True)
    p.add_argument("--name", required=True, help="Minari dataset id, (namespace/)name-vN")
    p.add_argument("--model", type=existing_file, default=None, help="agent to record (medium-expert: the medium one)")
    p.add_argument("--expert-model", type=existing_file, default=None, help="expert for ref_max_score instead of training one")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--policy", default="MlpPolicy", help="policy of trained agents")
    p.add_argument("--ref-episodes", type=positive_int, default=20, help="episodes for ref_min_score / ref_max_score")
    p.add_argument("--save-agents", type=Path, default=None, help="folder for the trained agents (expert.zip, medium.zip)")
    p.add_argument(
        "--conf", type=existing_file, default=None, help="dt.yml with the collect settings (default: the package's)"
    )
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads (1 is fastest for these small networks)")
    p.add_argument("--medium-timesteps", type=positive_int, default=None, help="medium agent's budget (default: dt.yml's)")
    p.add_argument(
        "--allow-below-threshold", action="store_true", help="write the dataset even if the expert misses dt.yml's threshold"
    )
    for name, help_text in (("dt-train", "train a Decision Transformer"), ("dt-compare", "dt vs equiv-dt over seeds")):
        p = sub.add_parser(name, help=help_text)
        p.add_argument("--dataset", required=True, help="local Minari dataset id")
        p.add_argument("--steps", type=positive_int, default=10_000, help="gradient steps")
        p.add_argument("--conf", type=existing_file, default=None, help="DT YAML file (default: the package's dt.yml)")
        p.add_argument("--out", type=Path, default=None)
        p.add_argument("--timestep-embedding", action="store_true", default=None, help="add an (invariant) timestep embedding")
        for key, kind in _dt_options().items():
            p.add_argument(f"--{key.replace('_', '-')}", type=dt_setting(key, kind), default=None)
    sub.choices["dt-train"].add_argument("--model", default="equiv-dt", choices=MODELS)
    sub.choices["dt-train"].add_argument("--seed", type=non_negative_int, default=0)
    sub.choices["dt-train"].add_argument("--threads", type=positive_int, default=None, help="torch threads")
    sub.choices["dt-compare"].add_argument("--seeds", type=positive_int, default=5)
    sub.choices["dt-compare"].add_argument("--jobs", type=positive_int, default=2)
    sub.choices["dt-compare"].add_argument("--models", default=",".join(MODELS))
    p = sub.add_parser("dt-eval", help="evaluate a Decision Transformer checkpoint by rollouts")
    p.add_argument("--checkpoint", type=existing_file, required=True)
    p.add_argument("--episodes", type=positive_int, default=10)
    p.add_argument("--target-return", type=finite_float, default=None, help="default: the checkpoint's")
    p.add_argument("--seed", type=non_negative_int, default=0)


def run_command(args: argparse.Namespace) -> None:
    if args.command in OFFLINE:
        run_offline(args)
        return
    out = args.out or Path("results") / f"{args.command}-{args.algo}-{args.env}"
    if args.command == "compare":
        from sb3_equivariant.experiments.compare import compare

        compare(args.algo, args.env, args.seeds, args.timesteps, args.jobs, args.policies, out, args.conf, args.eval_freq,
                args.eval_episodes, args.threshold, args.overwrite)  # fmt: skip
    else:
        from sb3_equivariant.experiments.generalize import generalize

        generalize(args.algo, args.env, args.seeds, args.timesteps, args.jobs, out, args.coordinate, args.episodes,
                   args.conf, args.overwrite)  # fmt: skip
    print(f"results in {out}")


def run_offline(args: argparse.Namespace) -> None:
    if args.command == "collect":
        import torch as th

        from sb3_equivariant.offline.collect import collect

        th.set_num_threads(args.threads)

        collect(args.env, args.algo, args.quality, args.episodes, args.name, args.model, args.expert_model, args.seed,
                args.policy, args.ref_episodes, args.save_agents, args.conf, args.medium_timesteps,
                args.allow_below_threshold)  # fmt: skip
        return
    if args.command == "dt-eval":
        from sb3_equivariant.offline.train import dt_eval

        dt_eval(args.checkpoint, args.episodes, args.target_return, args.seed)
        return
    overrides = {key: getattr(args, key) for key in [*_dt_options(), "timestep_embedding"]}
    slug = args.dataset.replace("/", "-")
    if args.command == "dt-train":
        import torch as th

        from sb3_equivariant.offline.train import dt_train

        if args.threads is not None:
            th.set_num_threads(args.threads)
        out = args.out or Path("results") / f"dt-{slug}-{args.model}-seed{args.seed}"
        dt_train(args.dataset, args.model, args.steps, args.seed, out, args.conf, **overrides)
        print(f"results in {out}")
    else:
        from sb3_equivariant.offline.compare import dt_compare

        out = args.out or Path("results") / f"dt-compare-{slug}"
        models = [m.strip() for m in args.models.split(",") if m.strip()]
        dt_compare(args.dataset, args.seeds, args.steps, args.jobs, out, models, args.conf, args.overwrite, **overrides)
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
        train(argv[1:])  # rl_zoo3 handles its own Ctrl-C (it saves the model)
        return
    parser = build_parser()
    args = parser.parse_args(argv)
    name = f"sb3-equivariant {args.command}"
    try:
        with interrupts_raise():
            run_command(args)
    except Interrupted as interrupt:
        print(f"{name}: stopped by {signal.Signals(interrupt.signum).name}", file=sys.stderr)
        raise SystemExit(interrupt.exit_code) from None
    except Exception as error:
        if args.debug:
            raise
        if isinstance(error, IncompleteResults):
            print(f"{name}: {_one_line(error)}", file=sys.stderr)
            raise SystemExit(1) from None
        if isinstance(error, (ValueError, FileNotFoundError, FileExistsError)):  # UserError is a ValueError
            print(f"{name}: error: {_one_line(error)}", file=sys.stderr)
            raise SystemExit(2) from None
        print(f"{name}: error: {type(error).__name__}: {_one_line(error)} (--debug shows the traceback)", file=sys.stderr)
        raise SystemExit(1) from None


if __name__ == "__main__":
    main()

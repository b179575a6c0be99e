"""``sb3-equivariant``: train (a thin rl_zoo3 wrapper), compare arms over seeds, test mirrored-side generalisation."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sb3_equivariant.experiments.compare import ARMS, default_conf


def train(argv: list[str]) -> None:
    """rl_zoo3's ``train`` with the plugin imported, the package's YAML file by default and the progress bar on."""
    from rl_zoo3.train import train as zoo_train

    args = list(argv)
    if "--gym-packages" not in args:
        args += ["--gym-packages", "sb3_equivariant"]
    if not {"-conf", "--conf-file"} & set(args):
        algo = args[args.index("--algo") + 1] if "--algo" in args else "ppo"
        args += ["-conf", str(default_conf(algo))]
    if not {"-P", "--progress"} & set(args):
        args.append("--progress")
    sys.argv = ["sb3-equivariant train", *args]
    zoo_train()


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["train"]:
        train(argv[1:])
        return
    parser = argparse.ArgumentParser(prog="sb3-equivariant", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("train", help="rl_zoo3 train with the plugin and the package's YAML files (rl_zoo3's arguments)")
    for name, help_text in (
        ("compare", "train arms over seeds and aggregate"),
        ("generalize", "train on one side, test both"),
    ):
        p = sub.add_parser(name, help=help_text)
        p.add_argument("--algo", default="ppo")
        p.add_argument("--env", default="CartPole-v1")
        p.add_argument("--seeds", type=int, default=3)
        p.add_argument("--timesteps", type=int, default=50_000)
        p.add_argument("--jobs", type=int, default=2)
        p.add_argument("--conf", type=Path, default=None, help="rl-zoo YAML file (default: the package's)")
        p.add_argument("--out", type=Path, default=None, help="results folder (default: results/<command>-<algo>-<env>)")
    compare_parser = sub.choices["compare"]
    compare_parser.add_argument("--policies", default="EquivMlpPolicy,MlpPolicy", help=f"arms among {', '.join(ARMS)}")
    compare_parser.add_argument("--eval-freq", type=int, default=None, help="default: timesteps / 20")
    compare_parser.add_argument("--eval-episodes", type=int, default=10)
    compare_parser.add_argument("--threshold", type=float, default=None, help="default: the YAML's threshold")
    generalize_parser = sub.choices["generalize"]
    generalize_parser.add_argument("--coordinate", type=int, default=None, help="observation coordinate deciding the side")
    generalize_parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args(argv)
    out = args.out or Path("results") / f"{args.command}-{args.algo}-{args.env}"
    if args.command == "compare":
        from sb3_equivariant.experiments.compare import compare

        arms = [a.strip() for a in args.policies.split(",") if a.strip()]
        compare(args.algo, args.env, args.seeds, args.timesteps, args.jobs, arms, out, args.conf, args.eval_freq,
                args.eval_episodes, args.threshold)  # fmt: skip
        print(f"results in {out}")
    else:
        from sb3_equivariant.experiments.generalize import generalize

        generalize(args.algo, args.env, args.seeds, args.timesteps, args.jobs, out, args.coordinate, args.episodes, args.conf)
        print(f"results in {out}")


if __name__ == "__main__":
    main()

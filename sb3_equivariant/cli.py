"""
``sb3-equivariant``: train (a thin rl_zoo3 wrapper), compare arms over seeds, test mirrored-side generalisation;
offline: collect Minari datasets, train, evaluate and compare (equivariant) Decision Transformers.
"""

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
    compare_parser.add_argument(
        "--policies",
        default="EquivMlpPolicy,MlpPolicy",
        help=f"arms among {', '.join(ARMS)}, or EquivMlpPolicy:GROUP for a registered group (e.g. "
        "EquivMlpPolicy:Reacher-v5/C8); the first arm's timesteps to threshold are divided by each other's",
    )
    compare_parser.add_argument("--eval-freq", type=int, default=None, help="default: timesteps / 20")
    compare_parser.add_argument("--eval-episodes", type=int, default=10)
    compare_parser.add_argument("--threshold", type=float, default=None, help="default: the YAML's threshold")
    generalize_parser = sub.choices["generalize"]
    generalize_parser.add_argument("--coordinate", type=int, default=None, help="observation coordinate deciding the side")
    generalize_parser.add_argument("--episodes", type=int, default=20)
    add_offline_parsers(sub)
    args = parser.parse_args(argv)
    if args.command in OFFLINE:
        run_offline(args)
        return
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
    p.add_argument("--episodes", type=int, required=True)
    p.add_argument("--name", required=True, help="Minari dataset id, (namespace/)name-vN")
    p.add_argument("--model", type=Path, default=None, help="agent to record (medium-expert: the medium one)")
    p.add_argument("--expert-model", type=Path, default=None, help="expert for ref_max_score instead of training one")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", default="MlpPolicy", help="policy of trained agents")
    p.add_argument("--ref-episodes", type=int, default=20, help="episodes for ref_min_score / ref_max_score")
    p.add_argument("--save-agents", type=Path, default=None, help="folder for the trained agents (expert.zip, medium.zip)")
    p.add_argument("--conf", type=Path, default=None, help="dt.yml with the collect settings (default: the package's)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest for these small networks)")
    p.add_argument("--medium-timesteps", type=int, default=None, help="medium agent's budget (default: dt.yml's)")
    for name, help_text in (("dt-train", "train a Decision Transformer"), ("dt-compare", "dt vs equiv-dt over seeds")):
        p = sub.add_parser(name, help=help_text)
        p.add_argument("--dataset", required=True, help="local Minari dataset id")
        p.add_argument("--steps", type=int, default=10_000, help="gradient steps")
        p.add_argument("--conf", type=Path, default=None, help="DT YAML file (default: the package's dt.yml)")
        p.add_argument("--out", type=Path, default=None)
        p.add_argument("--timestep-embedding", action="store_true", default=None, help="add an (invariant) timestep embedding")
        for key, kind in _dt_options().items():
            p.add_argument(f"--{key.replace('_', '-')}", type=kind, default=None)
    sub.choices["dt-train"].add_argument("--model", default="equiv-dt", choices=MODELS)
    sub.choices["dt-train"].add_argument("--seed", type=int, default=0)
    sub.choices["dt-train"].add_argument("--threads", type=int, default=None, help="torch threads")
    sub.choices["dt-compare"].add_argument("--seeds", type=int, default=5)
    sub.choices["dt-compare"].add_argument("--jobs", type=int, default=2)
    sub.choices["dt-compare"].add_argument("--models", default=",".join(MODELS))
    p = sub.add_parser("dt-eval", help="evaluate a Decision Transformer checkpoint by rollouts")
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--target-return", type=float, default=None, help="default: the checkpoint's")
    p.add_argument("--seed", type=int, default=0)


def run_offline(args: argparse.Namespace) -> None:
    if args.command == "collect":
        import torch as th

        from sb3_equivariant.offline.collect import collect

        th.set_num_threads(args.threads)

        collect(args.env, args.algo, args.quality, args.episodes, args.name, args.model, args.expert_model, args.seed,
                args.policy, args.ref_episodes, args.save_agents, args.conf, args.medium_timesteps)  # fmt: skip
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
        dt_compare(args.dataset, args.seeds, args.steps, args.jobs, out, models, args.conf, **overrides)
        print(f"results in {out}")


if __name__ == "__main__":
    main()

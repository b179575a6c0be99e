"""
Cost of equivariance, measured side by side in one run with 1 torch thread at equal hidden units (64, 64):
``predict()`` latency (batch 1 and 256) of PPO, TD3 and SAC policies, training wall time of PPO on CartPole-v1 and
of TD3 and SAC on InvertedPendulum-v5, the same for SAC on Reacher-v5 with the groups C2, C4 and C8 (the cost of
the group's order), and basis construction time. Writes ``benchmarks/results/overhead.md``.

    python benchmarks/overhead.py [--train-steps 50000] [--off-policy-steps 5000] [--repeats 3] [--predict-repeats 9]
"""

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch as th
import yaml
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.env_util import make_vec_env

import sb3_equivariant  # noqa: F401
from sb3_equivariant.groups import GroupSpec, get_group, symmetrizer

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "overhead.md"
POLICIES = ("MlpPolicy", "EquivMlpPolicy")
#: Reacher-v5 arms: the plain policy and the equivariant one with each order of rotation group
REACHER_ARMS = {"MlpPolicy": ("MlpPolicy", {})}
REACHER_ARMS |= {f"C{n}": ("EquivMlpPolicy", {"group": f"Reacher-v5/C{n}"}) for n in (2, 4, 8)}


def ppo_cartpole_params() -> dict:
    """``hyperparams/ppo.yml``'s CartPole-v1 entry as PPO arguments, schedules made by rl_zoo3."""
    params = dict(yaml.safe_load((ROOT / "hyperparams" / "ppo.yml").read_text())["CartPole-v1"])
    for key in ("n_envs", "n_timesteps", "policy", "callback"):
        params.pop(key, None)
    return ExperimentManager._preprocess_schedules(params)


def predict_latency(
    algo, env_id: str, batch: int, repeats: int, calls: int = 2000, arms: dict | None = None
) -> dict[str, float]:
    """
    Median over repeats of the mean ``predict()`` time in microseconds, arms interleaved.

    :param arms: Arm name to (policy, extra policy_kwargs); default: ``MlpPolicy`` and ``EquivMlpPolicy``
    """
    arms = arms or {p: (p, {}) for p in POLICIES}
    models = {name: algo(p, env_id, seed=0, policy_kwargs=dict(net_arch=[64, 64], **kw)) for name, (p, kw) in arms.items()}
    obs = np.random.default_rng(0).normal(size=(batch, models["MlpPolicy"].observation_space.shape[0])).astype(np.float32)
    if batch == 1:
        obs = obs[0]
    times: dict[str, list[float]] = {p: [] for p in models}
    for _ in range(repeats):
        for policy, model in models.items():
            for _ in range(100):
                model.predict(obs, deterministic=True)
            start = time.perf_counter()
            for _ in range(calls):
                model.predict(obs, deterministic=True)
            times[policy].append((time.perf_counter() - start) / calls * 1e6)
    return {p: statistics.median(t) for p, t in times.items()}


def training_time(make_model, steps: int, repeats: int, arms=POLICIES) -> dict[str, float]:
    """Median over repeats of training wall time in seconds, arms interleaved; ``make_model(arm, seed)``."""
    times: dict[str, list[float]] = {p: [] for p in arms}
    for repeat in range(repeats):
        for policy in arms:
            model = make_model(policy, repeat)
            start = time.perf_counter()
            model.learn(steps)
            times[policy].append(time.perf_counter() - start)
    return {p: statistics.median(t) for p, t in times.items()}


def ppo_cartpole(policy: str, seed: int) -> PPO:
    return PPO(policy, make_vec_env("CartPole-v1", n_envs=8, seed=seed), seed=seed, **ppo_cartpole_params())


def off_policy(algo):
    def make(policy: str, seed: int):
        return algo(policy, "InvertedPendulum-v5", learning_starts=1000, policy_kwargs=dict(net_arch=[64, 64]), seed=seed)

    return make


def sac_reacher(arm: str, seed: int) -> SAC:
    policy, kwargs = REACHER_ARMS[arm]
    return SAC(policy, "Reacher-v5", learning_starts=1000, policy_kwargs=dict(net_arch=[64, 64], **kwargs), seed=seed)


def group_row(prefix: list, times: dict[str, float], digits: int) -> str:
    """A row of the group-order table: the times of every arm, each group's ratio to plain, and C8 / C2."""
    plain = times["MlpPolicy"]
    cells = [*prefix, *(f"{times[arm]:.{digits}f}" for arm in REACHER_ARMS)]
    cells += [f"{times[arm] / plain:.3f}x" for arm in REACHER_ARMS if arm != "MlpPolicy"]
    cells.append(f"{times['C8'] / times['C2']:.3f}x")
    return "| " + " | ".join(map(str, cells)) + " |"


def basis_times() -> list[tuple[str, float]]:
    """Time to build every block basis of a policy from an empty cache."""
    rot90, reflect = np.array([[0.0, -1.0], [1.0, 0.0]]), np.diag([1.0, -1.0])
    groups = {
        "CartPole-v1 (C2)": get_group("CartPole-v1"),
        "InvertedPendulum-v5 (C2)": get_group("InvertedPendulum-v5"),
        "D4 on the plane": GroupSpec.from_generators([rot90, reflect], [rot90, reflect]),
        "Reacher-v5/C4": get_group("Reacher-v5/C4"),
        "Reacher-v5/C8": get_group("Reacher-v5/C8"),
    }
    out = []
    for name, spec in groups.items():
        symmetrizer._CACHE.clear()
        start = time.perf_counter()
        pairs = [
            (spec.obs, spec.regular),
            (spec.regular, spec.regular),
            (spec.regular, spec.action),
            (spec.regular, spec.trivial),
        ]
        for rep_in, rep_out in pairs:
            symmetrizer.equivariant_basis(rep_in, rep_out)
            symmetrizer.invariant_basis(rep_out)
        out.append((name, time.perf_counter() - start))
    return out


def ratio_row(prefix: list, times: dict[str, float], digits: int, target: str) -> str:
    """A table row: the prefix cells, both times, their ratio (equivariant / plain) and the target."""
    ratio = times["EquivMlpPolicy"] / times["MlpPolicy"]
    cells = [*prefix, f"{times['MlpPolicy']:.{digits}f}", f"{times['EquivMlpPolicy']:.{digits}f}", f"{ratio:.3f}x", target]
    return "| " + " | ".join(map(str, cells)) + " |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--train-steps", type=int, default=50_000)
    parser.add_argument("--off-policy-steps", type=int, default=5_000)
    parser.add_argument("--repeats", type=int, default=3, help="interleaved repeats of each training run")
    parser.add_argument("--predict-repeats", type=int, default=9, help="interleaved repeats of each predict() timing")
    args = parser.parse_args()
    th.set_num_threads(1)

    lines = [
        "# Overhead of equivariance",
        "",
        f"Command: `python benchmarks/overhead.py --train-steps {args.train_steps} --off-policy-steps "
        f"{args.off_policy_steps} --repeats {args.repeats} --predict-repeats {args.predict_repeats}` "
        f"(1 torch thread, {platform.machine()}, Python "
        f"{platform.python_version()}, torch {th.__version__}). Equal hidden units (64, 64) for both arms; medians over "
        "interleaved repeats. Ratios are equivariant / plain.",
        "",
        "## `predict()` latency (deterministic)",
        "",
        "| algo | env | batch | MlpPolicy (µs) | EquivMlpPolicy (µs) | ratio | target |",
        "|---|---|---|---|---|---|---|",
    ]
    for algo, env_id in (
        (PPO, "CartPole-v1"),
        (PPO, "InvertedPendulum-v5"),
        (TD3, "InvertedPendulum-v5"),
        (SAC, "InvertedPendulum-v5"),
    ):
        for batch in (1, 256):
            t = predict_latency(algo, env_id, batch, args.predict_repeats)
            lines.append(ratio_row([algo.__name__, env_id, batch], t, 1, "<= 1.05x"))
            print(lines[-1], flush=True)
    lines += [
        "",
        "## Training wall time",
        "",
        "PPO: `hyperparams/ppo.yml`. TD3 and SAC: SB3 defaults with `learning_starts=1000` (one gradient step per env step).",
        "",
        "| algo | env | steps | MlpPolicy (s) | EquivMlpPolicy (s) | ratio | target |",
        "|---|---|---|---|---|---|---|",
    ]
    runs = [
        ("PPO", "CartPole-v1", args.train_steps, ppo_cartpole),
        ("TD3", "InvertedPendulum-v5", args.off_policy_steps, off_policy(TD3)),
        ("SAC", "InvertedPendulum-v5", args.off_policy_steps, off_policy(SAC)),
    ]
    for name, env_id, steps, make_model in runs:
        t = training_time(make_model, steps, args.repeats)
        lines.append(ratio_row([name, env_id, steps], t, 2, "<= 1.10x"))
        print(lines[-1], flush=True)
    lines += [
        "",
        "## Cost of the group's order: SAC on Reacher-v5, C2, C4 and C8 at equal hidden units",
        "",
        "Plain `MlpPolicy` and `EquivMlpPolicy` with the rotation groups `Reacher-v5/C2`, `/C4` and `/C8`, all (64, 64)",
        "hidden units (32, 16 and 8 channels). C2 and C4 act by signed permutations (weights by one gather); C8's 45",
        "degree rotations do not (the first layer's weights by a matmul over its basis). Training: `learning_starts=1000`.",
        "",
        "| measurement | MlpPolicy | C2 | C4 | C8 | C2 / plain | C4 / plain | C8 / plain | C8 / C2 |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for batch in (1, 256):
        t = predict_latency(SAC, "Reacher-v5", batch, args.predict_repeats, arms=REACHER_ARMS)
        lines.append(group_row([f"`predict()` batch {batch} (µs)"], t, 1))
        print(lines[-1], flush=True)
    t = training_time(sac_reacher, args.off_policy_steps, args.repeats, arms=tuple(REACHER_ARMS))
    lines.append(group_row([f"training, {args.off_policy_steps} steps (s)"], t, 2))
    print(lines[-1], flush=True)
    lines += [
        "",
        "## Basis construction (all blocks of a policy, empty cache)",
        "",
        "| group | time (s) | target |",
        "|---|---|---|",
    ]
    for name, seconds in basis_times():
        lines.append(f"| {name} | {seconds:.4f} | < 0.1 s |")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text("\n".join(lines) + "\n")
    print(f"wrote {RESULTS.relative_to(ROOT)}", file=sys.stderr)


if __name__ == "__main__":
    main()

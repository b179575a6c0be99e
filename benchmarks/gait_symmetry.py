"""
How symmetric the gaits of a finished locomotion comparison are: each run's final model (with its saved
normalisation statistics) walks deterministic episodes from seeded resets, and three measures are taken per episode.

- **Stance asymmetry**: for each body and its mirror image that touch the floor, the fraction of steps each is in
  contact; the largest difference over the pairs (0: both feet of a walker share the ground time equally).
- **Side difference**: ``mean_t |o(t) - F o(t)|^2 / (2 mean_t |o(t) - mean o|^2)``, how far each state is from its
  own mirror image: 0 when the two sides move in unison (a walker hopping on both legs together, which is what an
  exactly equivariant policy does from an exactly symmetric state: it cannot break the symmetry), about 1 for states
  unrelated to their images.
- **Mirror-shift error**: a symmetric alternating gait is its own mirror image half a period later,
  ``o(t + tau) = F o(t)``: ``min over tau >= 1 of mean_t |o(t + tau) - F o(t)|^2``, normalised as above (0: a
  symmetric gait, in unison or alternating; about 1: no such relation). ``tau`` up to half the steps measured.

The last two are taken over an episode's steps after its first 50, in raw observations; episodes of fewer than 200
steps get no mirror-shift error. The runs' models are read from the results folder, where ``compare`` keeps them
(they are not committed: re-running the comparison's command makes them). The table gives each arm's IQM over runs of
the per-run means, and each run. Writes ``benchmarks/results/gait_symmetry-FOLDER.md``, FOLDER the results folder's
name.

    python benchmarks/gait_symmetry.py docs/results/ppo-Walker2d-v5 [--episodes 3]
"""

import argparse
import json
import sys
import warnings
import zipfile
from collections.abc import Iterator
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import sb3_equivariant  # noqa: F401
from sb3_equivariant.construction import GROUP_RECORDS, legacy_records, record_of
from sb3_equivariant.experiments.arms import measured_group, parse_arm
from sb3_equivariant.experiments.entries import algorithm_class
from sb3_equivariant.experiments.runs import Run
from sb3_equivariant.experiments.stats import iqm
from sb3_equivariant.experiments.zoo import zoo_folder
from sb3_equivariant.groups import get_group
from sb3_equivariant.groups.mujoco_mirror import MujocoMirror, Reflection
from sb3_equivariant.groups.registry import WALKER_MIRRORS
from sb3_equivariant.wrappers import DEFAULT_PERIOD, GaitClock

ROOT = Path(__file__).resolve().parent.parent
SETTLE = 50
MIN_STEPS = 200
MEASURES = {
    "stance_asymmetry": "stance asymmetry",
    "side_difference": "side difference",
    "mirror_shift_error": "mirror-shift error",
    "phase_lag": "phase lag",
}
KEYS = ("return", "length", "distance", *MEASURES)


def number(value: float) -> str:
    """Three decimals, or n/a for NaN."""
    return f"{value:.3f}" if np.isfinite(value) else "n/a"


def floor_contacts(env: gym.Env) -> set[int]:
    """The bodies touching the world body's geoms (the floor) in the current state."""
    model, data = env.unwrapped.model, env.unwrapped.data
    bodies = set()
    for contact in data.contact[: data.ncon]:
        a, b = model.geom_bodyid[contact.geom1], model.geom_bodyid[contact.geom2]
        if a == 0 or b == 0:
            bodies.add(int(a or b))
    return bodies


def side_measures(obs: np.ndarray, mirror: np.ndarray) -> tuple[float, float]:
    """The side difference and mirror-shift error (module docstring) of ``obs`` (steps, dim); ``mirror`` is ``F``."""
    obs = obs[SETTLE:]
    images = obs @ mirror.T
    scale = 2 * np.mean(np.sum((obs - obs.mean(0)) ** 2, axis=1))
    difference = np.mean(np.sum((obs - images) ** 2, axis=1)) / scale
    if len(obs) + SETTLE < MIN_STEPS:
        return float(difference), float("nan")
    shifted = [np.mean(np.sum((obs[tau:] - images[:-tau]) ** 2, axis=1)) for tau in range(1, len(obs) // 2)]
    return float(difference), float(min(shifted) / scale)


def phase_lag(obs: np.ndarray, mirror: np.ndarray) -> float:
    """The phase lag (module docstring) of ``obs`` (steps, dim); ``mirror`` is ``F``; NaN without a period."""
    obs = obs[SETTLE:]
    dim = len(mirror)
    pairs = [(i, j) for i in range(dim) for j in range(i + 1, dim) if abs(mirror[i, j]) == 1]
    if not pairs or len(obs) + SETTLE < MIN_STEPS:
        return float("nan")
    i, j = max(pairs, key=lambda p: obs[:, p[0]].var() + obs[:, p[1]].var())
    x, y = obs[:, i] - obs[:, i].mean(), mirror[i, j] * obs[:, j]
    y = y - y.mean()

    def correlation(a: np.ndarray, b: np.ndarray, tau: int) -> float:
        a, b = a[tau:], b[: len(b) - tau]
        return float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-12))

    auto = np.array([correlation(x, x, tau) for tau in range(len(x) // 2)])
    below = np.flatnonzero(auto < 0)
    if not len(below):
        return float("nan")
    period = int(below[0] + np.argmax(auto[below[0] :]))
    if auto[period] <= 0:
        return float("nan")
    lag = int(np.argmax([correlation(y, x, tau) for tau in range(period)]))
    return lag / period


def load_model(path: Path, group_name: str | None, algo: str = "ppo", env: GymEnv | None = None) -> BaseAlgorithm:
    """
    A run's final model. Models of equivariant and mirror-loss policies saved before model files kept their group's
    record lack it; for those the record of the arm's group (the one they were trained with) is given to ``load``.
    ``group_name`` is ``None`` for plain policies; ``env`` is needed by models with a ``HerReplayBuffer``.
    """
    kwargs = {"device": "cpu", "env": env}
    if group_name is not None and legacy_records(path) is None and GROUP_RECORDS not in json.loads(_data(path)):
        kwargs[GROUP_RECORDS] = {"policy_kwargs": record_of(group_name, get_group(group_name))}
    return algorithm_class(algo).load(path, **kwargs)


def _data(path: Path) -> bytes:
    with zipfile.ZipFile(path) as archive:
        return archive.read("data")


def walk(
    model_path: Path, stats_path: Path, env_id: str, episodes: int, clock: float | None, group_name: str | None
) -> list[dict]:
    """Deterministic episodes of one run's final model (with a gait clock of that period, 0 the default), measured."""
    env = gym.make(env_id)
    if clock is not None:
        env = GaitClock(env, period=clock or DEFAULT_PERIOD)
    venv = VecNormalize.load(str(stats_path), DummyVecEnv([lambda: env]))
    venv.training, venv.norm_reward = False, False
    model = load_model(model_path, group_name)
    spec = get_group(env_id)
    mirror = MujocoMirror(env.unwrapped.model, Reflection(WALKER_MIRRORS[env_id]))
    partner = mirror.body_partner
    out = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=1000 + episode)
        raw, contacts, total, done, start = [obs], [], 0.0, False, float(env.unwrapped.data.qpos[0])
        while not done:
            action, _ = model.predict(venv.normalize_obs(obs[None]), deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action[0])
            raw.append(obs)
            contacts.append(floor_contacts(env))
            total, done = total + float(reward), terminated or truncated
        touching = {b for step in contacts for b in step}
        pairs = {tuple(sorted((b, partner[b]))) for b in touching}
        fraction = {b: np.mean([b in step for step in contacts]) for pair in pairs for b in pair}
        out.append(
            {
                "return": total,
                "length": len(contacts),
                "distance": float(env.unwrapped.data.qpos[0]) - start,
                "stance": {mirror.model.body_label(b): round(float(f), 3) for b, f in sorted(fraction.items())},
                "stance_asymmetry": max((abs(fraction[a] - fraction[b]) for a, b in pairs), default=0.0),
            }
        )
        body = np.array(raw)[:, : spec.obs_dim]
        out[-1]["side_difference"], out[-1]["mirror_shift_error"] = side_measures(body, spec.obs.matrices[1])
        out[-1]["phase_lag"] = phase_lag(body, spec.obs.matrices[1])
    venv.close()
    return out


def final_models(results: Path, settings: dict, arm: str) -> Iterator[tuple[int, Path, Path, str | None]]:
    """
    Each finished run of an arm whose final model is in the results folder: its seed, model file, normalisation
    statistics and the group name ``load_model`` needs (``None`` for plain policies: MlpPolicy and augmented keep
    none). Runs without a model (models are not committed: only where the comparison ran) are skipped, saying so.
    """
    env_id, parsed = settings["env"], parse_arm(arm)
    group_name = None if parsed.kind.policy == "MlpPolicy" else measured_group(parsed, env_id)
    for record in sorted(Run(arm, 0, results).dir.parent.glob("seed*/result.json")):
        seed = int(record.parent.name.removeprefix("seed"))
        folder = zoo_folder(Run(arm, seed, results), settings["algo"], env_id)
        model = folder / f"{env_id}.zip"
        if not model.exists():
            print(f"{arm} seed{seed}: no model at {model}, skipped", file=sys.stderr)
            continue
        yield seed, model, folder / env_id / "vecnormalize.pkl", group_name


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", type=Path, help="a compare results folder of a MuJoCo walker with a mirror")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--arms", type=lambda text: text.split(","), help="comma-separated arms (default: all)")
    parser.add_argument("--suffix", default="", help="appended to the output's name (gait_symmetry-FOLDER-SUFFIX.md)")
    args = parser.parse_args()
    args.results = args.results.resolve()
    th.set_num_threads(1)
    settings = json.loads((args.results / "settings.json").read_text())
    env_id = settings["env"]
    lines = [
        f"# Gait symmetry of the final models in `{args.results.relative_to(ROOT)}`",
        "",
        f"Command: `python benchmarks/gait_symmetry.py {args.results.relative_to(ROOT)} --episodes {args.episodes}"
        + (f" --arms {','.join(args.arms)}" if args.arms else "")
        + (f" --suffix {args.suffix}" if args.suffix else "")
        + "`. "
        f"{args.episodes} deterministic episodes per run (resets seeded 1000 on), in raw observations; the distance is "
        "the root's x displacement over an episode. Stance asymmetry: the largest difference in floor-contact "
        "fraction between a body and its mirror image. Side "
        "difference: how far each state is from its own mirror image (0: both sides in unison; about 1: unrelated). "
        "Mirror-shift error: how far a state is from the mirror image of an earlier one, at the best time shift (0: a "
        "symmetric gait, in unison or alternating; about 1: none). Phase lag: the time shift between the two legs' "
        "most moving joint, as a fraction of the motion's period (0: in unison, 0.5: alternating). The last three on "
        "the body's observation (a gait clock left out), only episodes of 200 steps or more.",
        "",
        f"| arm | runs | return (IQM) | episode length (IQM) | distance along x (IQM) | "
        f"{' | '.join(f'{m} (IQM)' for m in MEASURES.values())} |",
        f"|---|---|---|---|---|{'---|' * len(MEASURES)}",
    ]
    rows = []
    for arm in args.arms or settings["arms"]:
        per_run = []
        clock = parse_arm(arm).clock
        for seed, model, stats, group_name in final_models(args.results, settings, arm):
            episodes = walk(model, stats, env_id, args.episodes, clock, group_name)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # no episode long enough for the mirror-shift error
                run = {key: float(np.nanmean([e[key] for e in episodes])) for key in KEYS}
            per_run.append(run)
            stance = "; ".join(f"{k} {v}" for k, v in episodes[0]["stance"].items())
            rows.append(
                f"| {arm} | seed{seed} | {run['return']:.0f} | {run['length']:.0f} | {run['distance']:.2f} | "
                f"{' | '.join(number(run[m]) for m in MEASURES)} | {stance} |"
            )
            print(rows[-1], flush=True)
        if per_run:
            values = {key: np.array([r[key] for r in per_run]) for key in KEYS}
            measured = [
                number(iqm(v[np.isfinite(v)])) + ("" if np.isfinite(v).all() else f" ({np.isfinite(v).sum()} runs)")
                for v in (values[m] for m in MEASURES)
            ]
            lines.append(
                f"| {arm} | {len(per_run)} | {iqm(values['return']):.0f} | {iqm(values['length']):.0f} | "
                f"{iqm(values['distance']):.2f} | {' | '.join(measured)} |"
            )
    lines += [
        "",
        "Each run (means over its episodes; stance fractions of its first episode):",
        "",
        f"| arm | run | return | episode length | distance along x | {' | '.join(MEASURES.values())} | stance fractions |",
        f"|---|---|---|---|---|{'---|' * len(MEASURES)}---|",
        *rows,
    ]
    out = ROOT / "benchmarks" / "results" / f"gait_symmetry-{args.results.name}{'-' + args.suffix if args.suffix else ''}.md"
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out.relative_to(ROOT)}", file=sys.stderr)


if __name__ == "__main__":
    main()

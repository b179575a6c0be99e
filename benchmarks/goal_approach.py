"""
How the final models of a goal-conditioned maze comparison (PointMaze, AntMaze) approach their goals, and, for the
Ant, how symmetric its gaits are: each run's final model (with its saved normalisation statistics, where it has any)
runs deterministic episodes from seeded resets (the same starts and goals for every run), and per episode:

- **success**: within 0.45 of the goal at the last step (the maze's ``success``, what evaluations count), and
  **reached**: at any step;
- **success with the goal in sight** and **with a wall between**: success over the episodes whose straight line from
  the start to the goal stays in free cells, and over those where it crosses a wall (the way round is longer);
- **distance covered**: the goal distance at the start minus the smallest one reached, as a fraction of the start's
  (1: reached it, 0: never closer than at the start, below 0: only walked away);
- for AntMaze, **upright**: the fraction of steps with the Ant in its healthy height range, and **side difference**
  and **phase lag** of the Ant's body observation, as ``gait_symmetry.py`` defines them (how far each state is from
  its mirror image under the maze group's first mirror, and the time shift between the legs).

The runs' models are read from the results folder, where ``compare`` keeps them (they are not committed: re-running
the comparison's command makes them). Writes ``benchmarks/results/goal_approach-FOLDER.md``.

    python benchmarks/goal_approach.py docs/results/ppo-AntMaze_Open-v5 [--episodes 10]
"""

import argparse
import json
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import gymnasium_robotics  # noqa: F401  (registers the mazes)
import numpy as np
import torch as th
from gait_symmetry import final_models, load_model, number, phase_lag, side_measures
from gymnasium_robotics.envs.maze.maze_v4 import Maze
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import sb3_equivariant  # noqa: F401
from sb3_equivariant.experiments.stats import iqm
from sb3_equivariant.groups import get_group

ROOT = Path(__file__).resolve().parent.parent
GOAL_MEASURES = ("success", "reached", "success_in_sight", "success_wall_between", "covered")
BODY_MEASURES = ("upright", "side_difference", "phase_lag")


def mirror_of_body(env_id: str) -> np.ndarray:
    """The maze group's first non-identity element on the Ant's ``observation`` key."""
    spec = get_group(env_id)
    matrices = spec.key_representation("observation").matrices
    return next(m for m in matrices if not np.allclose(m, np.eye(len(m))))


def wall_between(maze: Maze, start: np.ndarray, goal: np.ndarray) -> bool:
    """Whether the straight line from ``start`` to ``goal`` crosses a wall cell of the maze's map."""
    for fraction in np.linspace(0.0, 1.0, 201):
        row, column = maze.cell_xy_to_rowcol(start + fraction * (goal - start))
        if maze.maze_map[row][column] == 1:
            return True
    return False


def walls_between(env_id: str, episodes: int) -> list[bool]:
    """For each seeded episode ``walk`` runs, whether a wall stands between its start and its goal."""
    env = gym.make(env_id)
    blocked = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=1000 + episode)
        blocked.append(wall_between(env.unwrapped.maze, obs["achieved_goal"], obs["desired_goal"]))
    env.close()
    return blocked


def walk(model_path: Path, stats_path: Path, settings: dict, blocked: list[bool], group_name: str | None) -> list[dict]:
    """Deterministic episodes of one run's final model (one per entry of ``blocked``, see ``walls_between``), measured."""
    env_id = settings["env"]
    env = gym.make(env_id)
    venv = DummyVecEnv([lambda: env])
    if stats_path.exists():
        venv = VecNormalize.load(str(stats_path), venv)
        venv.training, venv.norm_reward = False, False
    model = load_model(model_path, group_name, settings["algo"], venv)
    walker = getattr(env.unwrapped, "ant_env", None)
    mirror = mirror_of_body(env_id) if walker is not None else None
    out = []
    for episode, wall in enumerate(blocked):
        obs, _ = env.reset(seed=1000 + episode)
        start = float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"]))
        nearest, reached, upright, body, done, info = start, False, [], [obs["observation"]], False, {}
        while not done:
            observation = {k: v[None] for k, v in obs.items()}
            if isinstance(venv, VecNormalize):
                observation = venv.normalize_obs(observation)
            action, _ = model.predict(observation, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action[0])
            nearest = min(nearest, float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])))
            reached = reached or bool(info["success"])
            if walker is not None:
                upright.append(bool(walker.is_healthy))
                body.append(obs["observation"])
            done = terminated or truncated
        success = float(info["success"])
        measured = {
            "success": success,
            "reached": float(reached),
            "success_in_sight": float("nan") if wall else success,
            "success_wall_between": success if wall else float("nan"),
            "covered": (start - nearest) / start,
        }
        if walker is not None:
            difference, _ = side_measures(np.array(body), mirror)
            measured |= {
                "upright": float(np.mean(upright)),
                "side_difference": difference,
                "phase_lag": phase_lag(np.array(body), mirror),
            }
        out.append(measured)
    venv.close()
    return out


LABELS = {"success_in_sight": "success, goal in sight", "success_wall_between": "success, wall between"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", type=Path, help="a compare results folder of a PointMaze or AntMaze env")
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args()
    args.results = args.results.resolve()
    th.set_num_threads(1)
    settings = json.loads((args.results / "settings.json").read_text())
    ant = settings["env"].startswith("AntMaze")
    measures = GOAL_MEASURES + (BODY_MEASURES if ant else ())
    folder_name = args.results.relative_to(ROOT) if args.results.is_relative_to(ROOT) else args.results
    labels = [LABELS.get(m, m.replace("_", " ")) for m in measures]
    header = "| arm | runs | " + " | ".join(f"{label} (IQM)" for label in labels) + " |"
    blocked = walls_between(settings["env"], args.episodes)
    rows, table = [], []
    for arm in settings["arms"]:
        per_run = []
        for seed, model, stats, group_name in final_models(args.results, settings, arm):
            episodes = walk(model, stats, settings, blocked, group_name)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # the mean of no episodes (no wall between): n/a
                run = {m: float(np.nanmean([e[m] for e in episodes])) for m in measures}
            per_run.append(run)
            rows.append(f"| {arm} | seed{seed} | " + " | ".join(number(run[m]) for m in measures) + " |")
            print(rows[-1], flush=True)
        if per_run:
            values = {m: np.array([r[m] for r in per_run]) for m in measures}
            cells = [number(iqm(v[np.isfinite(v)])) if np.isfinite(v).any() else "n/a" for v in values.values()]
            table.append(f"| {arm} | {len(per_run)} | " + " | ".join(cells) + " |")
    body = (
        " Upright: the share of steps in the Ant's healthy height range; side difference and phase lag of the Ant's "
        "observation under the maze's first mirror, as in `gait_symmetry.py` (side difference 0: both sides in unison, "
        "about 1: unrelated; phase lag 0.5: legs alternating)."
        if ant
        else ""
    )
    lines = [
        f"# Goal approach of the final models in `{folder_name}`",
        "",
        f"Command: `python benchmarks/goal_approach.py {folder_name} --episodes {args.episodes}`. {args.episodes} "
        "deterministic episodes per run (resets seeded 1000 on: the same starts and goals for every run). Success: at "
        "the goal at the last step; reached: at any step; with the goal in sight / a wall between: success over the "
        f"episodes whose straight line from start to goal stays in free cells / crosses a wall ({sum(blocked)} of "
        f"{args.episodes} episodes); covered: the share of the start's goal distance closed at the nearest.{body}",
        "",
        header,
        "|---|---|" + "---|" * len(measures),
        *table,
        "",
        "Each run (means over its episodes):",
        "",
        header.replace("runs | ", "run | ").replace(" (IQM)", ""),
        "|---|---|" + "---|" * len(measures),
        *rows,
    ]
    out = ROOT / "benchmarks" / "results" / f"goal_approach-{args.results.name}.md"
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out.relative_to(ROOT)}", file=sys.stderr)


if __name__ == "__main__":
    main()

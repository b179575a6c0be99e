"""
Resumable pilot: does plain SB3 SAC ("MultiInputPolicy", no equivariance) learn goal-conditioned Ant locomotion in an
AntMaze task of gymnasium-robotics within a CPU budget? Trains in chunks of ``--chunk`` steps; after each chunk it saves
the model and the replay buffer atomically into ``--out`` and appends a row to ``--out/progress.csv``: timesteps, the
success rate (``info["success"]`` at any step of the episode, and at its last step) and mean return over ``--eval-episodes``
deterministic episodes of a separate evaluation env with fixed reset seeds, wall seconds (cumulative over resumes) and
training steps/s of the chunk.
Run again with the same arguments to resume from the last saved chunk up to ``--total`` steps; ``--table`` prints
``--out/progress.csv`` as the Markdown table of ``benchmarks/results/antmaze_pilot.md`` instead.

    python benchmarks/antmaze_pilot.py --env AntMaze_UMazeDense-v5 --her --net 128,128 --total 1000000 --chunk 10000 \
        --seed 0 --out /work/pilots/antmaze_umazedense_her_128_seed0
"""

import argparse
import csv
import os
import time
from pathlib import Path

import gymnasium as gym
import gymnasium_robotics  # type: ignore[import-untyped]
import numpy as np
import torch as th
from stable_baselines3 import SAC, HerReplayBuffer

gym.register_envs(gymnasium_robotics)
FIELDS = ["timesteps", "success_rate", "final_success_rate", "mean_return", "wall_s", "chunk_steps_per_s"]


def evaluate(model: SAC, env: gym.Env, episodes: int, seed: int) -> tuple[float, float, float]:
    """Success at any step, success at the last step and return, averaged over episodes with fixed reset seeds."""
    reached, final, returns = [], [], []
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        done, ret, hit = False, 0.0, bool(info["success"])
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            ret += float(reward)
            hit = hit or bool(info["success"])
            done = terminated or truncated
        reached.append(hit)
        final.append(bool(info["success"]))
        returns.append(ret)
    return float(np.mean(reached)), float(np.mean(final)), float(np.mean(returns))


def save_atomic(model: SAC, out: Path) -> None:
    """Replay buffer first, then the model: a model file never refers to steps missing from the saved buffer."""
    model.save_replay_buffer(out / "replay_buffer.tmp.pkl")
    os.replace(out / "replay_buffer.tmp.pkl", out / "replay_buffer.pkl")
    model.save(out / "model.tmp.zip")
    os.replace(out / "model.tmp.zip", out / "model.zip")


def print_table(csv_path: Path) -> None:
    """``progress.csv`` as a Markdown table (wall time in minutes)."""
    print("| timesteps | success rate | final success rate | mean return | wall time (min) | steps/s of the chunk |")
    print("|---|---|---|---|---|---|")
    with open(csv_path, newline="") as f:
        for row in csv.DictReader(f):
            print(
                f"| {int(row['timesteps']):,} | {float(row['success_rate']):.1f} | {float(row['final_success_rate']):.1f} | "
                f"{float(row['mean_return']):.2f} | {float(row['wall_s']) / 60:.0f} | {float(row['chunk_steps_per_s']):.1f} |"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="AntMaze_UMazeDense-v5")
    parser.add_argument("--her", action=argparse.BooleanOptionalAction, default=True)
    parser.add_argument("--net", default="256,256", help="hidden units of actor and critics, comma separated")
    parser.add_argument("--total", type=int, default=1_000_000)
    parser.add_argument("--chunk", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--learning-starts", type=int, default=10_000)
    parser.add_argument("--buffer-size", type=int, default=1_000_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--table", action="store_true", help="print --out/progress.csv as a Markdown table and stop")
    args = parser.parse_args()
    if args.table:
        print_table(args.out / "progress.csv")
        return

    th.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    env, eval_env = gym.make(args.env), gym.make(args.env)
    if (args.out / "model.zip").exists():
        model = SAC.load(args.out / "model.zip", env=env)
        model.load_replay_buffer(args.out / "replay_buffer.pkl")  # HER warns that it truncates the unfinished episode
        assert model.replay_buffer is not None
        print(f"resumed at {model.num_timesteps} steps, buffer holds {model.replay_buffer.size()}", flush=True)
    else:
        model = SAC(
            "MultiInputPolicy",
            env,
            buffer_size=args.buffer_size,
            learning_starts=args.learning_starts,
            replay_buffer_class=HerReplayBuffer if args.her else None,
            replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future") if args.her else None,
            policy_kwargs=dict(net_arch=[int(n) for n in args.net.split(",")]),
            seed=args.seed,
            verbose=0,
        )
    csv_path = args.out / "progress.csv"
    if not csv_path.exists():
        with open(csv_path, "w", newline="") as f:
            csv.writer(f).writerow(FIELDS)
    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    wall = float(rows[-1]["wall_s"]) if rows else 0.0  # cumulative over resumes: training, saving and evaluation

    while model.num_timesteps < args.total:
        steps = min(args.chunk, args.total - model.num_timesteps)
        start = time.perf_counter()
        model.learn(steps, reset_num_timesteps=False)
        chunk_s = time.perf_counter() - start
        save_atomic(model, args.out)
        success, final, ret = evaluate(model, eval_env, args.eval_episodes, seed=10_000 + args.seed)
        wall += time.perf_counter() - start
        row = [model.num_timesteps, success, final, round(ret, 3), round(wall, 1), round(steps / chunk_s, 1)]
        with open(csv_path, "a", newline="") as f:
            csv.writer(f).writerow(row)
        print(dict(zip(FIELDS, row)), flush=True)


if __name__ == "__main__":
    main()

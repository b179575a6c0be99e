"""
Q-learning and memory, measured side by side in one run with 1 torch thread: how exact the equivariant DQN, QR-DQN
and RecurrentPPO policies are (at random weights and after training, against the plain policies), and their training
time per env step against the plain policy at the same width. Writes ``benchmarks/results/q_learning_and_memory.md``.

DQN and QR-DQN: the Q-values' permutation error ``|Q(F_g s) - P_g Q(s)|`` (every quantile), over 1,000 states of the
replay buffer. RecurrentPPO: one rollout of ``--sequence`` steps of the env (its episodes end and restart inside it,
each start zeroing the state), replayed step by step from the zero state with its mirror image; the largest error over
every step of the action distribution (probabilities; Gaussian mean and std), the value, and the hidden and cell
states of the actor's LSTM, each relative to its largest magnitude (at least 1): values are returns of tens, whose
float32 spacing is some 1e-6.

    python benchmarks/q_learning_and_memory.py [--train-steps 20000] [--cost-steps 8192] [--repeats 3] [--only TABLE]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import rl_zoo3.import_envs  # noqa: F401  (the NoVel envs)
import torch as th
import yaml
from rl_zoo3.exp_manager import ExperimentManager
from sb3_contrib import QRDQN, RecurrentPPO
from stable_baselines3 import DQN
from stable_baselines3.common.env_util import make_vec_env

import sb3_equivariant  # noqa: F401
from sb3_equivariant.groups import find_group
from sb3_equivariant.metrics import policy_equivariance_error

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "q_learning_and_memory.md"
ALGOS = {"dqn": DQN, "qrdqn": QRDQN, "ppo_lstm": RecurrentPPO}
PLAIN = {"dqn": "MlpPolicy", "qrdqn": "MlpPolicy", "ppo_lstm": "MlpLstmPolicy"}
EQUIVARIANT = {"dqn": "EquivMlpPolicy", "qrdqn": "EquivMlpPolicy", "ppo_lstm": "EquivMlpLstmPolicy"}
EXACTNESS = [("dqn", "CartPole-v1"), ("dqn", "LunarLander-v3"), ("dqn", "Acrobot-v1"), ("qrdqn", "CartPole-v1"),
             ("ppo_lstm", "CartPoleNoVel-v1"), ("ppo_lstm", "PendulumNoVel-v1")]  # fmt: skip
COST = [("dqn", "CartPole-v1"), ("dqn", "LunarLander-v3"), ("ppo_lstm", "CartPoleNoVel-v1"), ("ppo_lstm", "PendulumNoVel-v1")]


def entry(algo: str, env_id: str) -> tuple[dict, int]:
    """The package's YAML entry as the algorithm's arguments (rl_zoo3's schedules), without normalisation, and n_envs."""
    params = dict(yaml.safe_load((ROOT / "hyperparams" / f"{algo}.yml").read_text())[env_id])
    n_envs = int(params.pop("n_envs", 1))
    for key in ("n_timesteps", "policy", "callback", "normalize"):
        params.pop(key, None)
    params = ExperimentManager._preprocess_schedules(params)
    if isinstance(params.get("policy_kwargs"), str):
        params["policy_kwargs"] = eval(params["policy_kwargs"], {"nn": th.nn, "dict": dict})
    return params, n_envs


def make(algo: str, env_id: str, policy: str, seed: int):
    params, n_envs = entry(algo, env_id)
    return ALGOS[algo](policy, make_vec_env(env_id, n_envs=n_envs, seed=seed), seed=seed, **params)


def q_error(model) -> float:
    """The Q-values' permutation error over (up to) 1,000 replay-buffer states (random ones before training)."""
    size = model.replay_buffer.size() * model.n_envs
    if size:
        obs = model.replay_buffer.observations[: model.replay_buffer.size()].reshape(-1, model.observation_space.shape[0])
        obs = obs[np.random.default_rng(0).choice(len(obs), min(1000, len(obs)), replace=False)]
    else:
        obs = np.random.default_rng(0).normal(size=(1000, model.observation_space.shape[0])).astype(np.float32)
    return policy_equivariance_error(model, obs)


def rollout(model, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """One env's observations and episode starts over ``steps`` steps of the model's own stochastic policy."""
    env = make_vec_env(model.env.envs[0].spec.id, n_envs=1, seed=1)
    obs, state, start = env.reset(), None, np.ones(1, dtype=bool)
    observations, starts = [], []
    for _ in range(steps):
        observations.append(obs[0])
        starts.append(start[0])
        action, state = model.predict(obs, state=state, episode_start=start)
        obs, _, start, _ = env.step(action)
    return np.array(observations, dtype=np.float32), np.array(starts, dtype=np.float32)


def _outputs(distribution) -> th.Tensor:
    inner = distribution.distribution
    return inner.probs if isinstance(inner, th.distributions.Categorical) else th.cat([inner.mean, inner.stddev], -1)


def _relative(got: th.Tensor, reference: th.Tensor) -> float:
    """The largest ``|got - reference|``, relative to the largest ``|reference|`` (at least 1)."""
    return float((got - reference).abs().max()) / max(1.0, float(reference.abs().max()))


def recurrent_error(model, steps: int) -> float:
    """The largest error over every step of a rollout replayed with its mirror image (see the module docstring)."""
    policy, spec = model.policy, find_group(model.env.envs[0].spec.id)
    observations, starts = rollout(model, steps)
    hidden = policy.lstm_output_dim // spec.order
    worst = 0.0
    for g in range(1, spec.order):
        f, a = (th.tensor(np.array(m), dtype=th.float32) for m in (spec.obs.matrices[g], spec.action.matrices[g]))
        p = th.tensor(np.kron(np.eye(hidden), spec.obs.regular().matrices[g]), dtype=th.float32)
        shape = policy.lstm_hidden_state_shape
        state, mirrored = (th.zeros(shape), th.zeros(shape)), (th.zeros(shape), th.zeros(shape))
        with th.no_grad():
            for obs, start in zip(th.as_tensor(observations)[:, None], th.as_tensor(starts)[:, None]):
                distribution, next_state = policy.get_distribution(obs, state, start)
                expected = _outputs(distribution)
                n = a.shape[0]
                rep = a if expected.shape[-1] == n else th.block_diag(a, a.abs())
                mirrored_distribution, mirrored_next = policy.get_distribution(obs @ f.T, mirrored, start)
                pairs = [(_outputs(mirrored_distribution), expected @ rep.T)]
                value = policy.predict_values(obs, state, start)
                pairs.append((policy.predict_values(obs @ f.T, mirrored, start), value))
                pairs += [(m, s @ p.T) for m, s in zip(mirrored_next, next_state)]
                worst = max(worst, max(_relative(got, reference) for got, reference in pairs))
                state, mirrored = next_state, mirrored_next
    return worst


def exactness(train_steps: int, sequence: int) -> list[str]:
    lines = [
        "## Exactness",
        "",
        f"Seed 0; trained {train_steps} steps with the package's YAML entry (no normalisation). DQN/QR-DQN: the "
        "Q-values' permutation error, mean over elements, states and entries. RecurrentPPO: the largest error over "
        f"every step of a {sequence}-step rollout with its episode starts inside (distribution, value, LSTM states), "
        "relative to the largest magnitude of each (at least 1).",
        "",
        "| algo | env | policy | error at init | error trained | episode starts in the sequence |",
        "|---|---|---|---|---|---|",
    ]
    for algo, env_id in EXACTNESS:
        for policy in (EQUIVARIANT[algo], PLAIN[algo]):
            model = make(algo, env_id, policy, seed=0)
            measure = (lambda m: recurrent_error(m, sequence)) if algo == "ppo_lstm" else q_error
            at_init = measure(model)
            model.learn(train_steps)
            starts = f"{int(rollout(model, sequence)[1].sum())}" if algo == "ppo_lstm" else "-"
            lines.append(f"| {algo} | {env_id} | {policy} | {at_init:.1e} | {measure(model):.1e} | {starts} |")
            print(lines[-1], flush=True)
    return lines


def cost(steps: int, repeats: int) -> list[str]:
    lines = [
        "## Training time per env step",
        "",
        f"{steps} steps per run with the package's YAML entry (no normalisation), the plain and the equivariant "
        f"policy at the same width; median of {repeats} interleaved repeats (seeds 0, 1, ...).",
        "",
        "| algo | env | plain (ms/step) | equivariant (ms/step) | ratio | target |",
        "|---|---|---|---|---|---|",
    ]
    for algo, env_id in COST:
        times: dict[str, list[float]] = {PLAIN[algo]: [], EQUIVARIANT[algo]: []}
        for repeat in range(repeats):
            for policy in times:
                model = make(algo, env_id, policy, seed=repeat)
                start = time.perf_counter()
                model.learn(steps)
                times[policy].append((time.perf_counter() - start) / steps * 1e3)
        plain, equivariant = (statistics.median(times[p]) for p in (PLAIN[algo], EQUIVARIANT[algo]))
        lines.append(f"| {algo} | {env_id} | {plain:.3f} | {equivariant:.3f} | {equivariant / plain:.3f}x | <= 1.10x |")
        print(lines[-1], flush=True)
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--train-steps", type=int, default=20_000)
    parser.add_argument("--cost-steps", type=int, default=8192)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--sequence", type=int, default=600, help="steps of the RecurrentPPO rollouts measured")
    parser.add_argument("--only", choices=("exactness", "cost"), help="measure one table (the file keeps the other)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    th.set_num_threads(1)
    command = "python benchmarks/q_learning_and_memory.py " + " ".join(sys.argv[1:])
    tables = {}
    if args.only != "cost":
        tables["exactness"] = exactness(args.train_steps, args.sequence)
    if args.only != "exactness":
        tables["cost"] = cost(args.cost_steps, args.repeats)
    machine = f"1 torch thread, {platform.machine()}, Python {platform.python_version()}, torch {th.__version__}"
    made = f"Made by `{command}` ({machine})."
    sections = _kept_sections(args.out) | {name: "\n".join([lines[0], "", made, *lines[1:]]) for name, lines in tables.items()}
    header = "# Q-learning and memory\n"
    args.out.write_text(header + "".join(f"\n{sections[name]}\n" for name in ("exactness", "cost") if name in sections))


def _kept_sections(path: Path) -> dict[str, str]:
    """The tables an earlier run wrote, by name, to keep those this run does not measure."""
    if not path.exists():
        return {}
    text = path.read_text()
    found = {}
    for name, title in (("exactness", "## Exactness"), ("cost", "## Training time per env step")):
        if title in text:
            found[name] = title + text.split(title, 1)[1].split("\n## ", 1)[0].rstrip("\n")
    return found


if __name__ == "__main__":
    main()

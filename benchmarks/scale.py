"""
Cost of equivariance at robot scale, equivariant against plain at equal hidden units, side by side and interleaved:

- building a model and loading a saved one, each in a fresh process (time, and peak memory above the process's
  memory before the call; the build's peak includes one round of training updates, where gradients and optimiser
  states exist), for observation sizes 3 to 348 (Pendulum, CartPole, Walker2d, Ant, Humanoid) and widths 64 to 4096
  (8192 for TD3 on Pendulum-v1, SB3's large-model test);
- one training pass of the policy (forward and backward) at batch 64 and 256;
- ``predict()`` at batch 1, PPO on Ant-v5 (2 hidden layers) and TD3 and SAC on Pendulum-v1 (3 hidden layers), at 256
  to 4096 units;
- training per env step: PPO on Ant-v5 and Humanoid-v5 (``hyperparams/ppo.yml``'s Ant-v5 entry: 64 x 64 units,
  symmetric normalisation) and SAC on Reacher-v5 with the groups C8, SO(2) and O(2) (``hyperparams/sac.yml``'s entry);
- training's two phases, collecting and the updates, timed apart in short windows, for the same rows.

One thread for torch and for BLAS; torch's compiler stack is imported before anything is timed in both cases (it is
imported lazily by the first optimiser step otherwise). Writes ``benchmarks/results/scale.md``.

    python benchmarks/scale.py [--repeats 3] [--rounds 20] [--sections build,pass,predict,train,phases] [--quick]
        [--machine 'what else ran']
"""

import os

os.environ.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")

import argparse
import json
import platform
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "scale.md"
POLICIES = ("MlpPolicy", "EquivMlpPolicy")
WIDTHS = (64, 256, 1024, 4096)
#: (algorithm, env, widths, hidden layers)
BUILDS = [
    ("ppo", "CartPole-v1", WIDTHS, 2),
    ("ppo", "Walker2d-v5", WIDTHS, 2),
    ("ppo", "Ant-v5", WIDTHS, 2),
    ("ppo", "Humanoid-v5", WIDTHS, 2),
    ("td3", "Humanoid-v5", WIDTHS, 2),
    ("td3", "Pendulum-v1", (4096, 8192), 3),
]
QUICK_BUILDS = [("ppo", "Humanoid-v5", (64, 1024), 2), ("td3", "Pendulum-v1", (4096,), 3)]


# ------------------------------------------------------------------------------------------------ in a child
def _memory_kib(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"no {field} in /proc/self/status")


def _measured(call):
    """Time of ``call()`` and the peak resident memory above what the process held before it, in MiB."""
    Path("/proc/self/clear_refs").write_text("5")  # the peak (VmHWM) starts again from the current size
    before = _memory_kib("VmRSS")
    start = time.perf_counter()
    result = call()
    seconds = time.perf_counter() - start
    return result, seconds, (_memory_kib("VmHWM") - before) / 1024


def _imports():
    import torch as th

    th.set_num_threads(1)
    import torch._dynamo

    import sb3_equivariant  # noqa: F401

    return th


def _model_kwargs(algo: str, width: int, layers: int) -> dict:
    arch = [width] * layers
    if algo == "ppo":  # one small update: a rollout of 64 steps, one epoch of one minibatch
        return dict(n_steps=64, batch_size=64, n_epochs=1, policy_kwargs=dict(net_arch=dict(pi=arch, vf=arch)))
    return dict(learning_starts=64, batch_size=64, train_freq=1, gradient_steps=1, policy_kwargs=dict(net_arch=arch))


def child_build(algo: str, env_id: str, policy: str, width: int, layers: int, path: str) -> dict:
    """Build (and train one round), save: times and peaks."""
    _imports()
    import gymnasium as gym
    from stable_baselines3 import PPO, TD3

    cls = {"ppo": PPO, "td3": TD3}[algo]
    env = gym.make(env_id)
    kwargs = _model_kwargs(algo, width, layers)
    model, build, build_peak = _measured(lambda: cls(policy, env, seed=0, device="cpu", **kwargs))

    def train():
        model.learn(66 if algo == "td3" else 64)

    _, _, train_peak = _measured(train)
    model.save(path)
    return {"build": build, "build_peak": build_peak, "train_peak": max(build_peak, train_peak)}


def child_load(algo: str, env_id: str, path: str) -> dict:
    _imports()
    import gymnasium as gym
    from stable_baselines3 import PPO, TD3

    cls = {"ppo": PPO, "td3": TD3}[algo]
    env = gym.make(env_id)
    _, load, load_peak = _measured(lambda: cls.load(path, env=env, device="cpu"))
    return {"load": load, "load_peak": load_peak}


def in_child(*args: str) -> dict:
    done = subprocess.run([sys.executable, __file__, "--child", *args], capture_output=True, text=True, timeout=3600)
    if done.returncode != 0:
        raise RuntimeError(f"child {args} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------------------------------------ sections
def build_section(builds, repeats: int) -> list[str]:
    lines = [
        "## Build, load and peak memory (fresh processes)",
        "",
        f"Median of {repeats} interleaved repeats. Build: the model's constructor; load: `ALGO.load(path, env=env)`; "
        "peak: resident memory above the process's before the build, through the build and one round of training "
        "updates (PPO: a 64-step rollout and one minibatch; TD3: 2 gradient steps at batch 64). Hidden units are equal; "
        "the equivariant network has 1/|G| of the plain one's hidden-layer parameters.",
        "",
        "| algo | env | obs | hidden | build plain (s) | build equiv (s) | ratio | load plain (s) | load equiv (s) | ratio "
        "| peak plain (MiB) | peak equiv (MiB) | ratio |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    import gymnasium as gym

    for algo, env_id, widths, layers in builds:
        obs_dim = gym.make(env_id).observation_space.shape[0]
        for width in widths:
            runs = {p: [] for p in POLICIES}
            for repeat in range(repeats if width < 8192 else 1):
                for policy in POLICIES:
                    with tempfile.TemporaryDirectory() as folder:
                        path = str(Path(folder) / "model.zip")
                        record = in_child("build", algo, env_id, policy, str(width), str(layers), path)
                        record |= in_child("load", algo, env_id, path)
                    runs[policy].append(record)
                    print(algo, env_id, width, policy, repeat, record, flush=True)
            m = {p: {k: statistics.median(r[k] for r in runs[p]) for k in runs[p][0]} for p in POLICIES}
            plain, equiv = m["MlpPolicy"], m["EquivMlpPolicy"]
            lines.append(
                f"| {algo.upper()} | {env_id} | {obs_dim} | {layers} x {width} "
                f"| {plain['build']:.3f} | {equiv['build']:.3f} | {equiv['build'] / plain['build']:.2f}x "
                f"| {plain['load']:.3f} | {equiv['load']:.3f} | {equiv['load'] / plain['load']:.2f}x "
                f"| {plain['train_peak']:.0f} | {equiv['train_peak']:.0f} | {equiv['train_peak'] / plain['train_peak']:.2f}x |"
            )
    return lines


def _pass_seconds(policy, algo: str, obs, actions, calls: int) -> float:
    """Mean time of one forward and backward pass of the policy's training losses' networks."""
    if algo == "ppo":

        def once():
            values, log_prob, _entropy = policy.evaluate_actions(obs, actions)
            (values.sum() + log_prob.sum()).backward()

    else:

        def once():
            policy.actor(obs).sum().backward()
            sum(q.sum() for q in policy.critic(obs, actions)).backward()

    for _ in range(3):
        once()
    start = time.perf_counter()
    for _ in range(calls):
        once()
        policy.zero_grad(set_to_none=True)
    return (time.perf_counter() - start) / calls


def pass_section(builds, repeats: int) -> list[str]:
    th = _imports()
    import gymnasium as gym
    from stable_baselines3 import PPO, TD3

    lines = [
        "## One training pass (forward and backward), in one process",
        "",
        f"Median of {repeats} interleaved repeats of the mean over calls. PPO: `evaluate_actions` (value and "
        "log-probability); TD3: the actor and both critics.",
        "",
        "| algo | env | hidden | batch | plain (ms) | equiv (ms) | ratio |",
        "|---|---|---|---|---|---|---|",
    ]
    for algo, env_id, widths, layers in builds:
        env = gym.make(env_id)
        for width in widths:
            cls = {"ppo": PPO, "td3": TD3}[algo]
            models = {p: cls(p, env, seed=0, device="cpu", **_model_kwargs(algo, width, layers)) for p in POLICIES}
            for batch in (64, 256):
                obs = th.as_tensor([env.observation_space.sample() for _ in range(batch)], dtype=th.float32).reshape(batch, -1)
                actions = th.as_tensor([env.action_space.sample() for _ in range(batch)])
                if algo == "td3":
                    actions = actions.float().reshape(batch, -1)
                calls = max(3, min(200, int(2e9 / (batch * width * width * layers))))
                times = {p: [] for p in POLICIES}
                for _ in range(repeats):
                    for p, model in models.items():
                        times[p].append(_pass_seconds(model.policy, algo, obs, actions, calls))
                plain, equiv = (statistics.median(times[p]) * 1e3 for p in POLICIES)
                lines.append(
                    f"| {algo.upper()} | {env_id} | {layers} x {width} | {batch} | {plain:.3f} | {equiv:.3f} "
                    f"| {equiv / plain:.2f}x |"
                )
                print(lines[-1], flush=True)
            del models
    return lines


#: (algorithm, env, hidden layers) of the ``predict()`` rows, each at every width of ``PREDICT_WIDTHS``
PREDICTS = [("ppo", "Ant-v5", 2), ("td3", "Pendulum-v1", 3), ("sac", "Pendulum-v1", 3)]
PREDICT_WIDTHS = (256, 1024, 2048, 4096)


def _predict_seconds(model, obs, calls: int) -> float:
    """Mean time of one deterministic ``predict()`` of one observation."""
    start = time.perf_counter()
    for _ in range(calls):
        model.predict(obs, deterministic=True)
    return (time.perf_counter() - start) / calls


def predict_section(builds, repeats: int) -> list[str]:
    _imports()
    import gymnasium as gym
    import numpy as np
    from stable_baselines3 import PPO, SAC, TD3

    windows = 10 * repeats + 1
    lines = [
        "## `predict()` at batch 1, in one process",
        "",
        f"`model.predict(obs, deterministic=True)` for one observation, timed in {windows} short windows (about 20 ms "
        "each) per arm, the arms alternating window by window and taking turns to go first; times are the medians of "
        "the windows' mean times, the ratio is the median of the ratios of each pair of neighbouring windows (which "
        "cancels the machine's slower and faster spells). The equivariant networks' weights come from their cache. "
        "Hidden units are equal.",
        "",
        "| algo | env | hidden | plain (µs) | equiv (µs) | ratio |",
        "|---|---|---|---|---|---|",
    ]
    quick = builds is QUICK_BUILDS
    for algo, env_id, layers in PREDICTS[:1] if quick else PREDICTS:
        env = gym.make(env_id)
        obs = np.random.default_rng(0).normal(size=env.observation_space.shape).astype(np.float32)
        for width in PREDICT_WIDTHS[:2] if quick else PREDICT_WIDTHS:
            cls = {"ppo": PPO, "td3": TD3, "sac": SAC}[algo]
            kwargs = _model_kwargs("ppo" if algo == "ppo" else "td3", width, layers)
            models = {p: cls(p, env, seed=0, device="cpu", **kwargs) for p in POLICIES}
            calls = max(2, int(2e-2 / _predict_seconds(models["MlpPolicy"], obs, 20)))  # warms both arms up too
            _predict_seconds(models["EquivMlpPolicy"], obs, 20)
            times: dict[str, list[float]] = {p: [] for p in POLICIES}
            for window in range(windows):
                for p in POLICIES if window % 2 else POLICIES[::-1]:
                    times[p].append(_predict_seconds(models[p], obs, calls))
            plain, equiv = (statistics.median(times[p]) * 1e6 for p in POLICIES)
            ratio = statistics.median(e / p for p, e in zip(times["MlpPolicy"], times["EquivMlpPolicy"]))
            lines.append(f"| {algo.upper()} | {env_id} | {layers} x {width} | {plain:.0f} | {equiv:.0f} | {ratio:.2f}x |")
            print(lines[-1], flush=True)
            del models
    return lines


#: (algorithm, env, the equivariant arm's group or ``None`` for the env's)
TRAIN_ROWS = [
    ("PPO", "Ant-v5", None),
    ("PPO", "Humanoid-v5", None),
    ("SAC", "Reacher-v5", "Reacher-v5/C8"),
    ("SAC", "Reacher-v5", "Reacher-v5/SO2"),
    ("SAC", "Reacher-v5", "Reacher-v5/O2"),
]


#: SAC's chunk (env steps, each with its gradient step) and rounds per PPO round: the same steps as 256-step chunks, but
#: chunks short enough (about a quarter of a second) that the machine's speed seldom changes between the two arms'
SAC_CHUNK, SAC_ROUNDS = 32, 8


def _train_model(arm: str, env_id: str, seed: int, group: str | None = None):
    import yaml
    from arm_cost import ppo_params  # the same reading of an env's ppo.yml entry
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_equivariant.vec_normalize import SymmetricVecNormalize

    if env_id.startswith("Reacher"):
        params = dict(yaml.safe_load((ROOT / "hyperparams" / "sac.yml").read_text())["Reacher-v5"])
        params = {k: v for k, v in params.items() if k not in ("n_timesteps", "policy", "callback")}
        params["policy_kwargs"] = eval(params["policy_kwargs"])
        if arm == "EquivMlpPolicy":
            params["policy_kwargs"]["group"] = group
        return SAC(arm, make_vec_env("Reacher-v5", n_envs=1, seed=seed), seed=seed, device="cpu", **params)
    env = SymmetricVecNormalize(make_vec_env(env_id, n_envs=1, seed=seed))
    return PPO(arm, env, seed=seed, device="cpu", **ppo_params("Ant-v5"))


def _alternating(models: dict, windows: int, timed) -> tuple[list[float], list[float], list[float]]:
    """Each arm's seconds per window of ``timed`` and the ratios of neighbouring windows, the arms taking turns to go first."""
    seconds: dict[str, list[float]] = {p: [] for p in POLICIES}
    for w in range(windows):
        for p in POLICIES if w % 2 == 0 else POLICIES[::-1]:
            start = time.perf_counter()
            timed(models[p])
            seconds[p].append(time.perf_counter() - start)
    plain, equiv = seconds["MlpPolicy"], seconds["EquivMlpPolicy"]
    return plain, equiv, [e / p for p, e in zip(plain, equiv)]


def train_section(rounds: int) -> list[str]:
    _imports()
    lines = [
        "## Training per env step",
        "",
        "Each row trains one plain and one equivariant model side by side, in rounds: in each round both train one chunk "
        f"more (PPO: {rounds} rounds of one rollout of 2,048 steps and its updates; SAC: {rounds * SAC_ROUNDS} rounds of "
        f"{SAC_CHUNK} steps, after 1,000 learning starts that are not timed), the order of the two alternating from "
        "round to round. A round's ratio is the "
        "equivariant chunk's time over the plain one's, so a change of the machine's speed between rounds (which "
        "moves both alike) does not enter it. The table gives the median ratio over the rounds and its interquartile "
        "range, and the median rates. PPO: `hyperparams/ppo.yml`'s Ant-v5 entry (64 x 64, symmetric normalisation) on "
        "both envs; SAC: `hyperparams/sac.yml`'s Reacher-v5 entry (64 x 64), equivariant with the group named.",
        "",
        "| algo | env | group | plain (steps/s) | equiv (steps/s) | time per step / plain's: median | interquartile range |",
        "|---|---|---|---|---|---|---|",
    ]
    for algo, env_id, group in TRAIN_ROWS:
        chunk, n_rounds = (SAC_CHUNK, rounds * SAC_ROUNDS) if algo == "SAC" else (2048, rounds)
        models = {p: _train_model(p, env_id, 0, group) for p in POLICIES}
        if algo == "SAC":
            for model in models.values():
                model.learn(1000)  # the learning starts: no updates, not timed
        times = _alternating(models, n_rounds, lambda m, steps=chunk: m.learn(steps, reset_num_timesteps=False))
        q1, median, q3 = statistics.quantiles(times[2], n=4)
        plain, equiv = (chunk / statistics.median(t) for t in times[:2])
        lines.append(
            f"| {algo} | {env_id} | {group or env_id} | {plain:.0f} | {equiv:.0f} | {median:.2f}x | {q1:.2f}x to {q3:.2f}x |"
        )
        print(lines[-1], flush=True)
    return lines


#: Training's phases, timed apart: PPO's env steps per collecting window (a window of its updates is one epoch over the
#: rollout); SAC's windows are ``SAC_CHUNK`` env steps or gradient steps
PHASE_STEPS = 64


def _phases(algo: str, models: dict) -> dict:
    """Each phase's timed call and the factor from a window's seconds to seconds per env step (the models made ready)."""
    from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit

    callbacks = {}
    for model in models.values():
        model.learn(2048 if algo == "PPO" else 1000)  # PPO: a full rollout in the buffer; SAC: the learning starts
        callbacks[id(model)] = model._setup_learn(10**9, None, reset_num_timesteps=False)[1]
        callbacks[id(model)].on_training_start(locals(), globals())
    if algo == "PPO":
        epochs = next(iter(models.values())).n_epochs
        for model in models.values():
            model.n_epochs = 1
        return {  # the updates first: collecting empties the buffer
            "updates": (lambda m: m.train(), epochs / 2048),
            "collecting": (
                lambda m: m.collect_rollouts(m.env, callbacks[id(m)], m.rollout_buffer, PHASE_STEPS),
                1 / PHASE_STEPS,
            ),
        }

    def collect(model) -> None:
        every = TrainFreq(SAC_CHUNK, TrainFrequencyUnit.STEP)
        starts = model.learning_starts
        model.collect_rollouts(model.env, callbacks[id(model)], every, model.replay_buffer, learning_starts=starts)

    return {
        "updates": (lambda m: m.train(gradient_steps=SAC_CHUNK, batch_size=m.batch_size), 1 / SAC_CHUNK),
        "collecting": (collect, 1 / SAC_CHUNK),
    }


def phases_section(rounds: int) -> list[str]:
    _imports()
    windows = 10 * rounds
    lines = [
        "## Training's phases, timed apart",
        "",
        f"The rows of the training section, their two phases timed apart in {windows} windows each, the arms "
        "alternating window by window: collecting (the policy at batch 1, the env, PPO's normalisation and the buffer) "
        "and the updates. PPO: a collecting window is "
        f"{PHASE_STEPS} env steps, an updates window one of the 10 epochs over a rollout of 2,048 steps (32 minibatches "
        f"of 64); SAC: {SAC_CHUNK} env steps, or {SAC_CHUNK} gradient steps (one per env step). A time per env step "
        "is the median window's over its env steps (PPO's updates: ten median windows' over 2,048 steps); the ratio is "
        "the median of the neighbouring windows' ratios, with their interquartile range.",
        "",
        "| algo | env | group | phase | plain (µs per env step) | equiv (µs per env step) | ratio: median "
        "| interquartile range |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for algo, env_id, group in TRAIN_ROWS:
        models = {p: _train_model(p, env_id, 0, group) for p in POLICIES}
        for phase, (timed, per_step) in _phases(algo, models).items():
            plain, equiv, ratios = _alternating(models, windows, timed)
            q1, median, q3 = statistics.quantiles(ratios, n=4)
            a, b = (statistics.median(t) * per_step * 1e6 for t in (plain, equiv))
            lines.append(
                f"| {algo} | {env_id} | {group or env_id} | {phase} | {a:.0f} | {b:.0f} | {median:.2f}x "
                f"| {q1:.2f}x to {q3:.2f}x |"
            )
            print(lines[-1], flush=True)
    return lines


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        kind, *args = sys.argv[2:]
        if kind == "build":
            algo, env_id, policy, width, layers, path = args
            print(json.dumps(child_build(algo, env_id, policy, int(width), int(layers), path)))
        else:
            print(json.dumps(child_load(*args)))
        return
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--rounds", type=int, default=20, help="train: rounds of one chunk of training per arm; phases: ten windows per round"
    )
    parser.add_argument("--sections", default="build,pass,predict,train,phases")
    parser.add_argument("--quick", action="store_true", help="a few sizes only (a check that the script runs)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--machine", default="nothing else running", help="what else ran on the machine meanwhile")
    args = parser.parse_args()
    sections = args.sections.split(",")
    builds = QUICK_BUILDS if args.quick else BUILDS
    import torch as th

    command = "python benchmarks/scale.py " + shlex.join(sys.argv[1:])
    machine = (
        f"{platform.processor() or platform.machine()}, Python {platform.python_version()}, torch {th.__version__}, "
        f"1 thread for torch and for BLAS, {args.machine}"
    )
    made = {
        "build": build_section,
        "pass": pass_section,
        "predict": predict_section,
        "train": train_section,
        "phases": phases_section,
    }
    kept = _sections(args.out.read_text()) if args.out.exists() else {}
    for name in sections:
        section = made[name](args.rounds) if name in ("train", "phases") else made[name](builds, args.repeats)
        kept[name] = [section[0], "", f"Command: `{command.strip()}` ({machine}).", *section[1:]]
    lines = ["# Cost at robot scale", "", "Ratios are equivariant / plain; each section says the command that made it.", ""]
    for name in made:
        if name in kept:
            lines += [*kept[name], ""]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines))
    print("\n".join(lines))


def _sections(text: str) -> dict[str, list[str]]:
    """The sections of an earlier results file, by name (a run of some sections keeps the others as they were)."""
    titles = {
        "## Build": "build",
        "## One training pass": "pass",
        "## `predict()`": "predict",
        "## Training per env step": "train",
        "## Training's phases": "phases",
    }
    out: dict[str, list[str]] = {}
    name = None
    for line in text.rstrip("\n").split("\n"):
        if line.startswith("## "):
            name = next((n for title, n in titles.items() if line.startswith(title)), None)
            if name is not None:
                out[name] = []
        if name is not None:
            out[name].append(line)
    for lines in out.values():
        while lines and not lines[-1]:
            lines.pop()
    return out


if __name__ == "__main__":
    main()

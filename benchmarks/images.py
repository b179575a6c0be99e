"""
Image policies, measured with 1 torch thread: how exact ``EquivCnnPolicy`` is for every image group and algorithm (at
random weights and after training), and what it costs against the plain CNN of the same layers and channel widths
(``CnnPolicy`` with ``EquivCnnExtractor`` without a group): training time per env step side by side in one run, and
peak memory in fresh processes. Writes ``benchmarks/results/images.md``.

Exactness is the largest ``|pi(g s) - G_g pi(s)|`` over the group's elements, 256 states and the outputs (action
probabilities or Q-values, every quantile; a deterministic ``Box`` action; values and every critic's Q-value invariant),
relative to the largest output (at least 1). Inputs: MiniGrid's 7 x 7 views (DoorKey-5x5, seeded resets; MiniGrid's
small CNN) and random 84 x 84 RGB frames stacked 4 deep (``VecFrameStack``, then SB3's ``VecTransposeImage``;
``NatureCNN``'s layers). Only the left-right mirror is MiniGrid's symmetry; the other groups are measured on its views
as groups of the pixel grid (the network is exact to any, whatever the env).

    python benchmarks/images.py [--train-steps 2000] [--cost-steps 4096] [--repeats 3] [--only TABLE]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import minigrid  # noqa: F401  (registers the MiniGrid envs)
import numpy as np
import torch as th
from gymnasium import spaces
from minigrid.wrappers import ImgObsWrapper
from sb3_contrib import QRDQN
from stable_baselines3 import A2C, DQN, PPO, SAC, TD3
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.vec_env import VecFrameStack, VecTransposeImage

import sb3_equivariant  # noqa: F401  (registers the policy names)
from sb3_equivariant.groups import ImageGroupSpec, get_group
from sb3_equivariant.policies.cnn_features import EquivCnnExtractor

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "images.md"
ALGOS = {"ppo": PPO, "a2c": A2C, "dqn": DQN, "qrdqn": QRDQN, "sac": SAC, "td3": TD3}
SMALL = {
    "ppo": {"n_steps": 128, "batch_size": 64, "n_epochs": 4},
    "a2c": {"n_steps": 5},
    "dqn": {"learning_starts": 256, "buffer_size": 5000, "train_freq": 4, "target_update_interval": 500},
    "qrdqn": {"learning_starts": 256, "buffer_size": 5000, "train_freq": 4, "target_update_interval": 500},
    "sac": {"learning_starts": 64, "buffer_size": 2000, "batch_size": 32},
    "td3": {"learning_starts": 64, "buffer_size": 2000, "batch_size": 32},
}
FLIP_0, FLIP_1, TURN = np.diag([-1.0, 1.0]), np.diag([1.0, -1.0]), np.array([[0.0, -1.0], [1.0, 0.0]])
GRID_GROUPS = {"flip axis 0": [FLIP_0], "flip axis 1": [FLIP_1], "C4": [TURN], "D4": [FLIP_0, TURN]}
MINIGRID = "MiniGrid-DoorKey-5x5-v0"


class Frames(gym.Env):
    """Random 84 x 84 RGB frames (``Discrete(3)`` actions, or a 2-d ``Box`` with ``box=True``), no reward."""

    observation_space = spaces.Box(0, 255, (84, 84, 3), np.uint8)

    def __init__(self, box: bool = False) -> None:
        self.action_space = spaces.Box(-1, 1, (2,), np.float32) if box else spaces.Discrete(3)

    def _frame(self) -> np.ndarray:
        return self.np_random.integers(0, 256, self.observation_space.shape, dtype=np.uint8)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return self._frame(), {}

    def step(self, action):
        return self._frame(), 0.0, False, False, {}


def grid_group(name: str, n_actions: int, box: bool, channels: int = 3) -> ImageGroupSpec:
    """A group of the pixel grid on images of ``channels`` channels: the first generator swaps (flips) the first two
    actions (negates the first ``Box`` action), any other leaves the actions be."""
    gens = GRID_GROUPS[name]
    first = np.diag([-1.0, 1.0]) if box else np.eye(n_actions)[[1, 0, *range(2, n_actions)]]
    actions = [first] + [np.eye(n_actions)] * (len(gens) - 1)
    return ImageGroupSpec.from_generators(gens, [np.eye(channels)] * len(gens), actions, "box" if box else "discrete", name)


def make_env(inputs: str, box: bool, seed: int):
    if inputs == "minigrid":
        return VecTransposeImage(make_vec_env(MINIGRID, n_envs=1, seed=seed, wrapper_class=ImgObsWrapper))
    return VecTransposeImage(VecFrameStack(make_vec_env(Frames, n_envs=1, seed=seed, env_kwargs={"box": box}), 4))


def cases() -> list[tuple[str, str, str]]:
    """(algo, inputs, group name) for every measured combination."""
    out = [(algo, "minigrid", name) for algo in ("ppo", "a2c", "dqn", "qrdqn") for name in ("mirror", *GRID_GROUPS)]
    out += [(algo, "frames", name) for algo in ALGOS for name in GRID_GROUPS]
    return out


def group_of(algo: str, inputs: str, name: str) -> ImageGroupSpec:
    box = algo in ("sac", "td3")
    if name == "mirror":
        spec = get_group(MINIGRID)
        assert isinstance(spec, ImageGroupSpec)
        return spec
    if inputs == "minigrid":
        return grid_group(name, 7, box=False)
    return grid_group(name, 2 if box else 3, box).stacked(4)


def states(env, n: int = 256) -> np.ndarray:
    """``n`` observations of the env, as the policy sees them (random actions between them)."""
    obs, out = env.reset(), []
    for _ in range(n):
        out.append(obs[0])
        obs, *_ = env.step(np.array([env.action_space.sample()]))
    return np.stack(out)


def _relative(got: th.Tensor, reference: th.Tensor) -> float:
    return float((got - reference).abs().max()) / max(1.0, float(reference.abs().max()))


def error(model, spec: ImageGroupSpec, obs: np.ndarray) -> float:
    """The largest relative error over the elements and outputs (see the module docstring)."""
    worst = 0.0
    with th.no_grad():
        o = th.as_tensor(obs)
        for g in range(1, spec.order):
            og = th.as_tensor(spec.transform_obs(g, obs))
            action = th.as_tensor(spec.action.matrices[g], dtype=th.float32)
            for got, reference in outputs(model, o, og, action):
                worst = max(worst, _relative(got, reference))
    return worst


def feature_error(model, spec: ImageGroupSpec, obs: np.ndarray) -> tuple[float, float]:
    """
    The largest error of every features extractor of the policy, ``|phi(g s) - P_g phi(s)|`` (``P_g`` moving the
    regular channels' slots), relative to its largest feature; and the largest feature.
    """
    extractors = {id(m): m for m in model.policy.modules() if isinstance(m, EquivCnnExtractor)}.values()
    o = th.as_tensor(obs)
    worst, largest = 0.0, 0.0
    with th.no_grad():
        for extractor in extractors:
            features = extractor(preprocess_obs(o, model.observation_space, model.policy.normalize_images))
            slots = th.as_tensor(spec.network_group.obs.copies(features.shape[1] // spec.order).matrices, dtype=th.float32)
            scale = float(features.abs().max())
            largest = max(largest, scale)
            for g in range(1, spec.order):
                og = th.as_tensor(spec.transform_obs(g, obs))
                moved = extractor(preprocess_obs(og, model.observation_space, model.policy.normalize_images))
                worst = max(worst, float((moved - features @ slots[g].T).abs().max()) / max(scale, 1e-12))
    return worst, largest


def outputs(model, o: th.Tensor, og: th.Tensor, action: th.Tensor) -> list[tuple[th.Tensor, th.Tensor]]:
    """(output at ``g s``, what it must be) pairs of every output the model's policy has."""
    policy = model.policy
    if isinstance(model, (DQN, QRDQN)):
        net = policy.q_net if isinstance(model, DQN) else policy.quantile_net
        return [(net(og), net(o) @ action.T)]
    if isinstance(model, (SAC, TD3)):
        actions = policy._predict(o, deterministic=True)
        pairs = [(policy._predict(og, deterministic=True), actions @ action.T)]
        for q, qg in zip(policy.critic(o, actions), policy.critic(og, actions @ action.T)):
            pairs.append((qg, q))
        return pairs
    probs = policy.get_distribution(o).distribution.probs
    return [
        (policy.get_distribution(og).distribution.probs, probs @ action.T),
        (policy.predict_values(og), policy.predict_values(o)),
    ]


def make(algo: str, inputs: str, policy: str, spec: ImageGroupSpec | None, seed: int):
    kwargs: dict = {"features_extractor_class": EquivCnnExtractor} if policy == "CnnPolicy" else {"group": spec}
    kwargs["normalize_images"] = inputs != "minigrid"  # MiniGrid's pixels are indices, as the YAML entries keep them
    if algo in ("sac", "td3"):
        kwargs["net_arch"] = [64, 64]  # TD3's default 400 x 300 is no multiple of D4's order
    return ALGOS[algo](policy, make_env(inputs, algo in ("sac", "td3"), seed), seed=seed, policy_kwargs=kwargs, **SMALL[algo])


def exactness(train_steps: int) -> list[str]:
    lines = [
        "## Exactness",
        "",
        f"Seed 0; the largest relative error (see above) at random weights and after {train_steps} training steps "
        "(MiniGrid: DoorKey-5x5's rewards; frames: none, so training moves the weights without learning anything). "
        "Features: the CNNs' outputs after training, their largest error relative to their largest value, and that "
        "value (float32 round-off grows with the magnitudes a network reaches).",
        "",
        "| algo | inputs | group | order | error at init | error trained | features error trained | largest feature |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for algo, inputs, name in cases():
        spec = group_of(algo, inputs, name)
        model = make(algo, inputs, "EquivCnnPolicy", spec, seed=0)
        obs = states(make_env(inputs, algo in ("sac", "td3"), seed=1))
        at_init = error(model, spec, obs)
        model.learn(train_steps)
        shown = "MiniGrid's mirror" if name == "mirror" else name
        features, largest = feature_error(model, spec, obs)
        lines.append(
            f"| {algo} | {inputs} | {shown} | {spec.order} | {at_init:.1e} | {error(model, spec, obs):.1e} | {features:.1e} "
            f"| {largest:.3g} |"
        )
        print(lines[-1], flush=True)
    return lines


COST = [("ppo", "minigrid"), ("dqn", "minigrid"), ("ppo", "frames")]


def cost(steps: int, repeats: int) -> list[str]:
    lines = [
        "## Training time per env step",
        "",
        f"{steps} steps per run, the plain CNN and the equivariant one at the same layers and channel widths (MiniGrid: "
        "MiniGrid's small CNN, 128 features; frames: NatureCNN's, 512 features) with MiniGrid's mirror or the frames' "
        f"left-right flip; median of {repeats} interleaved repeats (seeds 0, 1, ...).",
        "",
        "| algo | inputs | plain (ms/step) | equivariant (ms/step) | ratio | target |",
        "|---|---|---|---|---|---|",
    ]
    for algo, inputs in COST:
        spec = group_of(algo, inputs, "mirror" if inputs == "minigrid" else "flip axis 1")
        times: dict[str, list[float]] = {"CnnPolicy": [], "EquivCnnPolicy": []}
        for repeat in range(repeats):
            for policy in times:
                model = make(algo, inputs, policy, spec, seed=repeat)
                start = time.perf_counter()
                model.learn(steps)
                times[policy].append((time.perf_counter() - start) / steps * 1e3)
        plain, equivariant = (statistics.median(times[p]) for p in times)
        lines.append(f"| {algo} | {inputs} | {plain:.3f} | {equivariant:.3f} | {equivariant / plain:.3f}x | <= 1.10x |")
        print(lines[-1], flush=True)
    return lines


def _memory_kib(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"no {field} in /proc/self/status")


def probe(algo: str, inputs: str, policy: str, steps: int) -> None:
    """In a fresh process: the peak resident memory of building the model and training it ``steps`` steps, in MiB."""
    th.set_num_threads(1)
    spec = group_of(algo, inputs, "mirror" if inputs == "minigrid" else "flip axis 1")
    Path("/proc/self/clear_refs").write_text("5")  # the peak (VmHWM) starts again from the current size
    before = _memory_kib("VmRSS")
    make(algo, inputs, policy, spec, seed=0).learn(steps)
    print(json.dumps({"peak": (_memory_kib("VmHWM") - before) / 1024}))


def memory(steps: int) -> list[str]:
    lines = [
        "## Peak memory",
        "",
        f"Resident memory above the process's before the build, through the build and {steps} training steps, each in a "
        "fresh process (the replay buffers' observations included: DQN keeps 5,000).",
        "",
        "| algo | inputs | plain (MiB) | equivariant (MiB) | ratio | target |",
        "|---|---|---|---|---|---|",
    ]
    for algo, inputs in COST:
        peaks = {}
        for policy in ("CnnPolicy", "EquivCnnPolicy"):
            command = [sys.executable, __file__, "--probe", algo, inputs, policy, str(steps)]
            finished = subprocess.run(command, check=True, capture_output=True, text=True)
            peaks[policy] = json.loads(finished.stdout.splitlines()[-1])
        plain, equivariant = (peaks[p]["peak"] for p in ("CnnPolicy", "EquivCnnPolicy"))
        lines.append(f"| {algo} | {inputs} | {plain:.0f} | {equivariant:.0f} | {equivariant / plain:.2f}x | <= 1.3x |")
        print(lines[-1], flush=True)
    return lines


TABLES = {"exactness": "## Exactness", "cost": "## Training time per env step", "memory": "## Peak memory"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--train-steps", type=int, default=2000)
    parser.add_argument("--cost-steps", type=int, default=4096)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--only", choices=tuple(TABLES), help="measure one table (the file keeps the others)")
    parser.add_argument("--probe", nargs=4, metavar=("ALGO", "INPUTS", "POLICY", "STEPS"), help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    if args.probe:
        probe(*args.probe[:3], int(args.probe[3]))
        return
    th.set_num_threads(1)
    command = "python benchmarks/images.py " + " ".join(sys.argv[1:])
    measured = {
        "exactness": lambda: exactness(args.train_steps),
        "cost": lambda: cost(args.cost_steps, args.repeats),
        "memory": lambda: memory(args.cost_steps),
    }
    tables = {name: make_table() for name, make_table in measured.items() if args.only in (None, name)}
    machine = f"1 torch thread, {platform.machine()}, Python {platform.python_version()}, torch {th.__version__}"
    made = f"Made by `{command}` ({machine})."
    sections = _kept_sections(args.out) | {name: "\n".join([lines[0], "", made, *lines[1:]]) for name, lines in tables.items()}
    header = "# Image policies\n"
    args.out.write_text(header + "".join(f"\n{sections[name]}\n" for name in TABLES if name in sections))


def _kept_sections(path: Path) -> dict[str, str]:
    """The tables an earlier run wrote, by name, to keep those this run does not measure."""
    if not path.exists():
        return {}
    text = path.read_text()
    found = {}
    for name, title in TABLES.items():
        if title in text:
            found[name] = title + text.split(title, 1)[1].split("\n## ", 1)[0].rstrip("\n")
    return found


if __name__ == "__main__":
    main()

"""
Networks built only to be replaced skip their initial draws, and every later random number, weight and training step
is the one it would have been. Draws are skipped only in a process with one Python thread (a test process may have
others, left by earlier tests), so the checks that need them skipped run in a fresh interpreter (``alone``).
"""

import json
import os
import subprocess
import sys
import threading
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import gymnasium as gym
import pytest
import torch as th
from minigrid.wrappers import ImgObsWrapper
from sb3_contrib import QRDQN, TQC, CrossQ
from stable_baselines3 import DDPG, DQN, SAC, TD3
from torch import nn

import sb3_equivariant  # noqa: F401
from sb3_equivariant.nn import draws
from sb3_equivariant.nn.draws import advance_generator, skipped_draws
from sb3_equivariant.policies import off_policy, q_learning, qrdqn


@pytest.mark.parametrize("count", [0, 1, 5, 623, 624, 625, 1248, 5000, 100_003])
@pytest.mark.parametrize("before", [0, 1, 700])
def test_advancing_the_generator_is_drawing_that_many_float32_numbers(count, before):
    th.manual_seed(count)
    th.rand(before)
    th.randn(3)  # a cached normal sample is part of the state too
    start = th.get_rng_state()
    th.empty(count).uniform_()
    drawn = th.get_rng_state(), th.rand(7), th.randn(7)
    th.set_rng_state(start)
    advance_generator(count)
    advanced = th.get_rng_state(), th.rand(7), th.randn(7)
    for a, b in zip(drawn, advanced):
        assert th.equal(a, b)


def test_while_another_thread_runs_every_draw_is_made():
    """Moving the generator on is not atomic: with other threads, which may draw meanwhile, nothing is skipped."""
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        th.manual_seed(0)
        plain = nn.Linear(30, 20)
        th.manual_seed(0)
        with skipped_draws() as skipped:
            built = nn.Linear(30, 20)
    finally:
        stop.set()
        other.join()
    assert th.equal(built.weight, plain.weight)
    skipped.check_replaced(built)


# ------------------------------------------------------------------- checks run alone, in a fresh interpreter
def inside_only_float32_uniform_draws_are_skipped():
    th.manual_seed(0)
    plain = nn.Linear(30, 20), nn.Linear(4, 3, dtype=th.float64), th.randn(5), nn.Linear(6, 2), th.rand(4)
    th.manual_seed(0)
    with skipped_draws() as skipped:
        built = nn.Linear(30, 20), nn.Linear(4, 3, dtype=th.float64), th.randn(5), nn.Linear(6, 2)
    assert th.equal(th.rand(4), plain[4])
    assert th.equal(built[1].weight, plain[1].weight) and th.equal(built[2], plain[2])  # made as they are
    assert not th.equal(built[3].weight, plain[3].weight)  # left unfilled
    skipped.check_replaced(nn.Linear(2, 2))


def draws_torch_refuses_are_refused_inside_too():
    with skipped_draws(), pytest.raises(RuntimeError, match="more than one element"):
        th.empty(1).expand(3).uniform_()
    with skipped_draws(), pytest.raises(RuntimeError, match=r"\[from, to\) range"):
        th.empty(3).uniform_(2.0, 1.0)


def keeping_a_network_built_with_its_draws_skipped_is_an_error():
    with skipped_draws() as skipped:
        module = nn.Sequential(nn.Linear(8, 8), nn.ReLU())
    module.append(nn.Linear(8, 2))
    with pytest.raises(RuntimeError, match=r"Sequential\.0\.weight was built with its initialisation skipped"):
        skipped.check_replaced(module)


def _image_env():
    return ImgObsWrapper(gym.make("MiniGrid-DoorKey-5x5-v0"))


def small() -> dict:
    return {"policy_kwargs": {"net_arch": [32, 32]}, "seed": 3}


MODELS = {
    "td3": lambda: TD3("EquivMlpPolicy", "Pendulum-v1", learning_starts=32, **small()),
    "ddpg": lambda: DDPG("EquivMlpPolicy", "InvertedPendulum-v5", learning_starts=32, **small()),
    "sac": lambda: SAC("EquivMlpPolicy", "Pendulum-v1", learning_starts=32, **small()),
    "tqc": lambda: TQC("EquivMlpPolicy", "InvertedPendulum-v5", learning_starts=32, **small()),
    "crossq": lambda: CrossQ("EquivMlpPolicy", "Pendulum-v1", learning_starts=32, **small()),
    "dqn": lambda: DQN("EquivMlpPolicy", "CartPole-v1", learning_starts=32, buffer_size=500, **small()),
    "qrdqn": lambda: QRDQN("EquivMlpPolicy", "CartPole-v1", learning_starts=32, buffer_size=500, **small()),
    "qrdqn-cnn": lambda: QRDQN("EquivCnnPolicy", _image_env(), learning_starts=32, buffer_size=500, seed=3),
}


def _fingerprint(make) -> list[th.Tensor]:
    model = make()
    made = [tensor.clone() for tensor in model.policy.state_dict().values()] + [th.get_rng_state()]
    model.learn(64)
    return made + [tensor.clone() for tensor in model.policy.state_dict().values()]


class _Drawn:
    """``skipped_draws()`` as the policies would use it with every draw made (no dispatch mode at all)."""

    def check_replaced(self, module: nn.Module) -> None:
        pass


@contextmanager
def _drawing() -> Iterator[_Drawn]:
    yield _Drawn()


def same_model_skipping_or_drawing(name: str):
    """
    A model built skipping the replaced draws is the one built making them: the same initial weights and generator
    state, and the same weights after 64 env steps (32 updates, or 8 for DQN and QR-DQN).
    """
    skipped: list[int] = []
    draws.advance_generator = lambda count: skipped.append(count) or advance_generator(count)
    try:
        skipping = _fingerprint(MODELS[name])
    finally:  # the next check starts from the module as it is
        draws.advance_generator = advance_generator
    assert sum(skipped) > 0
    for module in (off_policy, q_learning, qrdqn):
        module.skipped_draws = _drawing  # type: ignore[attr-defined]
    try:
        drawing = _fingerprint(MODELS[name])
    finally:
        for module in (off_policy, q_learning, qrdqn):
            module.skipped_draws = skipped_draws  # type: ignore[attr-defined]
    assert len(skipping) == len(drawing)
    for a, b in zip(skipping, drawing):
        assert th.equal(a, b)


CHECKS = {
    "inside only float32 uniform draws": inside_only_float32_uniform_draws_are_skipped,
    "draws torch refuses": draws_torch_refuses_are_refused_inside_too,
    "keeping a skipped network": keeping_a_network_built_with_its_draws_skipped_is_an_error,
    **{f"model {name}": lambda name=name: same_model_skipping_or_drawing(name) for name in MODELS},
}


def report() -> None:
    """Run every check (this process's only thread), print what each gave: "ok" or its traceback."""
    assert threading.active_count() == 1
    out = {}
    for name, check in CHECKS.items():
        try:
            check()
            out[name] = "ok"
        except (Exception, pytest.fail.Exception):  # every failure is reported, by name (pytest's own too)
            out[name] = traceback.format_exc()
    print(json.dumps(out))


@pytest.fixture(scope="module")
def alone(tmp_path_factory) -> dict[str, str]:
    """``report()`` in a fresh interpreter."""
    tests = str(Path(__file__).resolve().parent)
    done = subprocess.run(
        [sys.executable, "-c", "import test_skipped_draws; test_skipped_draws.report()"],
        cwd=tmp_path_factory.mktemp("alone"),
        env={**os.environ, "PYTHONPATH": os.pathsep.join([tests, os.environ.get("PYTHONPATH", "")])},
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("check", CHECKS)
def test_alone(alone, check):
    assert alone[check] == "ok", alone[check]

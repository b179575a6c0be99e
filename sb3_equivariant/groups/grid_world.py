"""
``check_grid_world``: tests MiniGrid's mirror (``minigrid.py``) by stepping a mirrored copy of the world (numpy only;
the worlds are MiniGrid's).

A MiniGrid world's state is its grid of objects, the agent's position and direction, what it carries, and the
positions the env keeps (its attributes named ``*_pos``: a goal, a target door, Memory's success and failure cells).
Its mirror image exchanges columns ``x`` and ``width - 1 - x`` and turns the agent's east into west, so that the agent
sees its view mirrored left-right.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_equivariant.groups.check import SymmetryReport
from sb3_equivariant.groups.image import ImageGroupSpec

#: The mirrored agent direction of each direction (0 east, 1 south, 2 west, 3 north)
_MIRRORED_DIRECTION = (2, 1, 0, 3)
#: Sampled states are reached by 0 to this many random actions from the previous one
MAX_SAMPLE_STEPS = 20


def mirrored_world(env: Any) -> Any:
    """
    A copy of a MiniGrid world (an unwrapped ``MiniGridEnv``), mirrored: the grid's columns exchanged, the agent's
    position and the env's ``*_pos`` attributes moved, its direction mirrored. The copy has the env's random state.

    :param env: The unwrapped MiniGrid env, after ``reset``
    """
    world = copy.deepcopy(env)
    width, height = world.grid.width, world.grid.height
    cells = [world.grid.get(x, y) for y in range(height) for x in range(width)]
    for y in range(height):
        for x in range(width):
            cell = cells[y * width + x]
            world.grid.set(width - 1 - x, y, cell)
            if cell is not None and cell.cur_pos is not None:
                cell.cur_pos = (width - 1 - x, y)
    for attribute, value in vars(world).items():
        if attribute.endswith("_pos") and value is not None and np.shape(value) == (2,):
            mirrored = (width - 1 - int(value[0]), int(value[1]))
            setattr(world, attribute, type(value)(mirrored) if isinstance(value, tuple) else np.array(mirrored))
    world.agent_dir = _MIRRORED_DIRECTION[world.agent_dir]
    return world


def _world_gap(env: Any, world: Any) -> bool:
    """Whether ``world`` differs from the mirror image of ``env``'s world (grid, agent position and direction)."""
    mirrored = mirrored_world(env)
    return (
        not np.array_equal(mirrored.grid.encode(), world.grid.encode())
        or tuple(mirrored.agent_pos) != tuple(world.agent_pos)
        or mirrored.agent_dir != world.agent_dir
    )


def _compare(base: Any, spec: ImageGroupSpec, action: int) -> tuple[dict[str, bool], bool]:
    """
    One comparison: what differs between the world stepped with ``action`` and its mirror image stepped with the
    mirrored action (the views before the step, the next views, the worlds after it, rewards, flags), and whether the
    world's episode ended.
    """
    world = mirrored_world(base)
    before = not np.array_equal(spec.transform_obs(1, base.gen_obs()["image"]), world.gen_obs()["image"])
    obs, reward, terminated, truncated, _ = base.step(action)
    obs_m, reward_m, terminated_m, truncated_m, _ = world.step(int(spec.transform_action(1, np.array(action))))
    checks = {
        "views before the step": before,
        "next views": not np.array_equal(spec.transform_obs(1, obs["image"]), obs_m["image"]),
        "worlds after the step": _world_gap(base, world),
        "rewards": reward != reward_m,
        "flags": (terminated, truncated) != (terminated_m, truncated_m),
    }
    return checks, terminated or truncated


def check_grid_world(env: gym.Env, env_id: str, spec: ImageGroupSpec, n_states: int, seed: int) -> SymmetryReport:
    """
    Test the mirror on a MiniGrid env: at sampled states, the mirrored world's view must be the mirrored view; after
    one random action in the world and its mirrored action in the mirrored world, the two worlds must be mirror images
    with equal rewards and flags. Exact or broken: a grid world has no round-off.

    :param env: The env (wrapped or not; its ``unwrapped`` is the MiniGrid world)
    :param env_id: Its id, for the report
    :param spec: The mirror (every non-identity element must flip the view's axis 0 only)
    :param n_states: Number of sampled states
    :param seed: Seed of the resets and the random actions
    """
    for g in range(1, spec.order):
        if not np.array_equal(spec.grid.matrices[g], np.diag([-1.0, 1.0])):
            return SymmetryReport(
                env_id, spec.name, n_states, "broken",
                f"element {g} does not flip the view's axis 0 alone, the only mirror of MiniGrid's egocentric view that "
                "a mirror of the world gives (the agent sits at the view's bottom edge)",
            )  # fmt: skip
    space = env.observation_space
    spec.check_spaces(space["image"] if isinstance(space, gym.spaces.Dict) else space, env.action_space)
    rng = np.random.default_rng(seed)
    base: Any = env.unwrapped  # a MiniGridEnv
    n_actions = spec.action_dim
    env.reset(seed=seed)
    failures: dict[str, int] = {}
    for _ in range(n_states):
        for _ in range(int(rng.integers(0, MAX_SAMPLE_STEPS + 1))):
            _, _, terminated, truncated, _ = env.step(int(rng.integers(n_actions)))
            if terminated or truncated:
                env.reset(seed=int(rng.integers(2**31)))
        checks, ended = _compare(base, spec, int(rng.integers(n_actions)))
        for what, failed in checks.items():
            failures[what] = failures.get(what, 0) + int(failed)
        if ended:
            env.reset(seed=int(rng.integers(2**31)))
    broken = {what: count for what, count in failures.items() if count}
    report = SymmetryReport(
        env_id, spec.name, n_states, "exact",
        f"the mirrored world follows the mirrored trajectory exactly ({n_states} states: views, worlds, rewards, flags)",
        termination_mismatches=failures["flags"], n_comparisons=n_states,
    )  # fmt: skip
    if broken:
        parts = [f"{count}/{n_states} {what} differ" for what, count in broken.items()]
        report.verdict = "broken"
        report.reason = "; ".join(parts) + f": '{spec.name}' is not a symmetry of {env_id}"
    return report

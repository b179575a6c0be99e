"""
``check_symmetry``: test empirically that a ``GroupSpec`` is a symmetry of an environment's dynamics (numpy only).

For sampled simulator states ``s`` and actions ``a``, and every non-identity element ``g``, one copy of the simulator
steps from ``(s, a)`` and one from ``(S_g s, G_g a)``. If the spec is a symmetry, the mirrored copy lands on the
mirrored next observation, ``obs'_g = F_g obs'``, with the same reward and termination flag; before stepping, also
``obs(S_g s) = F_g obs(s)`` (the observation and state matrices agree).

Verdicts, with the tolerances below (gaps are maxima of absolute differences over all states, elements and dims):

- ``"exact"``: next-observation and before-step gaps within ``EXACT_ATOL`` (float round-off), rewards within
  ``EXACT_ATOL`` and no termination mismatch.
- ``"approximate"``: the gaps are at most ``APPROX_RTOL`` of one step's movement of the observation, rewards
  (where terminations agree) within ``APPROX_RTOL`` of the mean reward, and at most ``APPROX_TERMINATION_RATE``
  of the comparisons disagree on termination. InvertedPendulum is here: its pole is modelled 1 mm off the hinge
  axis (``fromto="0 0 0 0.001 0 0.6"``), so the mirror is off by ~6e-3 per step, ~0.5% of the movement.
- ``"broken"``: anything else; a spec with one wrong sign moves the mirrored copy elsewhere by 16% to 400% of one
  step's movement (and more if the observation and state matrices disagree).
- ``"unchecked"``: the spec has no simulator-state matrices, so the dynamics could not be tested.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import gymnasium as gym
import numpy as np

from sb3_equivariant.groups.image import ImageGroupSpec
from sb3_equivariant.groups.registry import resolve_group
from sb3_equivariant.groups.rotation import RotationSpec
from sb3_equivariant.groups.simulator import Simulator, _wrappers
from sb3_equivariant.groups.spec import GroupSpec
from sb3_equivariant.groups.symmetry import Symmetry

Verdict = Literal["exact", "approximate", "broken", "unchecked"]

#: Largest gap still counted as exact. Exactly symmetric envs measure 0 (CartPole-v1, and InvertedPendulum with its
#: pole re-centred on the axis); float32 round-off is ~6e-8 per unit of magnitude, so this leaves a wide margin while
#: staying ~500x below InvertedPendulum's 1 mm asymmetry. Scaled by the observation magnitude when it exceeds 1.
EXACT_ATOL = 1e-5
#: Largest gap, as a fraction of the mean one-step movement of the observation (``relative_gap``), still counted as an
#: approximate symmetry. Measured with 200 states, seeds 0-9: InvertedPendulum-v4/v5 0.48%-0.60%; a single flipped
#: sign (each of the 4 observation dims, or the action) in CartPole-v1 or InvertedPendulum-v5 16%-430%. 3% sits
#: about 5x from both.
APPROX_RTOL = 0.03
#: Largest fraction of comparisons whose termination flags differ in an approximate symmetry (a small gap may cross
#: a termination threshold now and then). Measured: 0 for InvertedPendulum; 0%-21% for flipped-sign specs.
APPROX_TERMINATION_RATE = 0.02
#: Sampled states are reached by 0 to ``MAX_SAMPLE_STEPS`` random actions from the previous one (resetting the
#: env when it terminates or reaches its time limit).
MAX_SAMPLE_STEPS = 30
#: Elements of a continuous rotation group compared per sampled state: random angles (for O(2) half of them
#: reflected), drawn anew for every state
ROTATION_SAMPLES = 8


def _ratio(numerator: float, denominator: float) -> float:
    if denominator > 0:
        return numerator / denominator
    return 0.0 if numerator == 0 else float("inf")


@dataclass
class SymmetryReport:
    """
    Result of ``check_symmetry``. Gaps are maxima of absolute differences, over sampled states, non-identity elements
    and observation dims; ``nan`` when unchecked.

    :param env_id: Environment id (or class name)
    :param spec_name: Name of the group
    :param n_states: Number of sampled states
    :param verdict: ``"exact"``, ``"approximate"``, ``"broken"`` or ``"unchecked"``
    :param reason: Why the verdict was reached (the failed criteria for ``"broken"``)
    :param max_abs_gap: Largest ``|F_g obs' - obs'_g|``: mirrored next observation vs the mirrored copy's one
    :param max_obs_gap: Largest ``|F_g obs(s) - obs(S_g s)|`` before stepping (observation vs state matrices)
    :param movement: Mean over states of ``max |obs' - obs(s)|``, how far one step moves the observation
    :param relative_gap: ``max_abs_gap / movement``
    :param max_reward_gap: Largest ``|r - r_g|``
    :param relative_reward_gap: Largest ``|r - r_g|`` where the termination flags agree, over the mean ``|r|``
    :param termination_mismatches: Number of comparisons whose termination flags differ
    :param n_comparisons: Number of comparisons, ``n_states * (order - 1)``
    :param gap_per_dim: Largest next-observation gap of each observation dim (which dims break the symmetry)
    :param mask_mismatches: For an env with action masks (``action_masks()``): the comparisons at which the mask of
        the mirrored state is not the mirrored mask, ``mask(S_g s) != P_g mask(s)``
    :param mask_actions: The actions whose mask differs from their image's there
    """

    env_id: str
    spec_name: str
    n_states: int
    verdict: Verdict
    reason: str
    max_abs_gap: float = float("nan")
    max_obs_gap: float = float("nan")
    movement: float = float("nan")
    relative_gap: float = float("nan")
    max_reward_gap: float = float("nan")
    relative_reward_gap: float = float("nan")
    termination_mismatches: int = 0
    n_comparisons: int = 0
    gap_per_dim: np.ndarray = field(default_factory=lambda: np.zeros(0))
    mask_mismatches: int = 0
    mask_actions: tuple[int, ...] = ()

    @property
    def ok(self) -> bool:
        """Whether the spec passed (exact or approximate)."""
        return self.verdict in ("exact", "approximate")

    def summary(self) -> str:
        """One line: the verdict first, then the numbers behind it."""
        if self.verdict == "unchecked" or np.isnan(self.max_abs_gap):  # nothing stepped
            return f"{self.verdict}: {self.reason}"
        text = (
            f"{self.verdict}: next-state gap up to {self.max_abs_gap:.1e} "
            f"({self.relative_gap:.2%} of one step's movement, {self.movement:.1e}), "
            f"gap before stepping {self.max_obs_gap:.1e}, reward gap {self.max_reward_gap:.1e}, "
            f"{self.termination_mismatches}/{self.n_comparisons} termination mismatches"
        )
        if self.mask_mismatches:
            text += f", {self.mask_mismatches}/{self.n_comparisons} action masks not mirrored"
        if self.verdict == "exact":
            return text
        return f"{text}; {self.reason}"

    def __str__(self) -> str:
        return f"check_symmetry({self.env_id}, group '{self.spec_name}', {self.n_states} states): {self.summary()}"


def _env_id(env: gym.Env) -> str | None:
    return env.spec.id if env.spec is not None else None


def _sample(env: gym.Env, sim: Simulator, n_states: int, seed: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Realistic non-terminal states: a random walk, reset on termination or at the time limit."""
    rng = np.random.default_rng(seed)
    action_space = copy.deepcopy(env.action_space)
    action_space.seed(seed)
    max_steps = env.spec.max_episode_steps if env.spec is not None else None
    env.reset(seed=seed)
    episode_steps = 0
    states, actions = [], []
    for _ in range(n_states):
        for _ in range(int(rng.integers(0, MAX_SAMPLE_STEPS + 1))):
            _, _, terminated, truncated = sim.step(action_space.sample())
            episode_steps += 1
            if terminated or truncated or (max_steps is not None and episode_steps >= max_steps):
                env.reset()
                episode_steps = 0
        states.append(sim.get_state())
        actions.append(action_space.sample())
    return states, actions


def check_symmetry(
    env: str | gym.Env,
    spec: Symmetry | str | None = None,
    n_states: int = 200,
    seed: int = 0,
) -> SymmetryReport:
    """
    Test whether a group is a symmetry of an environment's dynamics, by stepping the simulator from sampled states
    and their mirror images (see the module docstring for the verdicts and tolerances). Deterministic given the seed.

    :param env: Gymnasium id (made with ``gymnasium.make`` and closed afterwards) or an env instance (it is reset and
        left in an arbitrary state: reset it before further use)
    :param spec: The group (a ``GroupSpec``, or a ``RotationSpec``: then ``ROTATION_SAMPLES`` random angles per
        state), a registry name, or ``None`` for ``get_group(env_id)``
    :param n_states: Number of sampled states; every one is compared for every non-identity element
    :param seed: Seed of the env reset, the action sampling and the walk lengths
    :return: The report; ``report.verdict`` is ``"unchecked"`` if the spec has no simulator-state matrices, and
        ``"broken"`` if an observation mask in the env's wrappers (``observation_mask``) does not commute with it, or
        if the env has action masks (``action_masks()``, as MaskablePPO reads them) and the mask of a sampled state's
        mirror image is not the permuted mask (the report names the actions)
    """
    if n_states < 1:
        raise ValueError(f"n_states must be at least 1, got {n_states}")
    owned = isinstance(env, str)
    env_id = env if isinstance(env, str) else (_env_id(env) or type(env.unwrapped).__name__)
    spec = resolve_group(spec, env, who="check_symmetry", fix="Pass spec=... (a registry name or a GroupSpec)")
    env_instance: gym.Env = gym.make(env) if isinstance(env, str) else env
    try:
        if isinstance(spec, ImageGroupSpec) and spec.simulator is not None:
            from sb3_equivariant.groups.grid_world import check_grid_world  # it imports this module

            return check_grid_world(env_instance, env_id, spec, n_states, seed)
        spec.check_spaces(env_instance.observation_space, env_instance.action_space)
        masks = [mask for mask in map(observation_mask, _wrappers(env_instance)) if mask is not None]
        failures = [failure for mask in masks for failure in mask_failures(spec, mask)]
        if failures:
            return SymmetryReport(env_id, spec.name, n_states, "broken", "; ".join(failures))
        if spec.simulator is None:
            return SymmetryReport(env_id, spec.name, n_states, "unchecked", _unchecked_reason(spec))
        return _check(env_instance, env_id, spec, n_states, seed)
    finally:
        if owned:
            env_instance.close()


def _unchecked_reason(spec: Symmetry) -> str:
    if spec.unchecked_reason:
        return f"the symmetry of the dynamics was not checked: {spec.unchecked_reason}"
    return (
        f"group '{spec.name}' has no simulator-state matrices, so the symmetry of the dynamics could not be checked; give "
        "GroupSpec state_matrices= and simulator= (RotationSpec: simulator=, state_dim= and state_pairs=) to check it"
    )


def _clock_failures(spec: GroupSpec) -> list[str]:
    """
    What is wrong with how a group acts on an env's gait clock (the last two state entries): each element must keep
    it or shift it by half a period (negate both entries), and some element must shift it. Any of these is a symmetry
    of the dynamics (the clock does not act on the body), but only a shifted clock is the gait clock's mirror: one
    left unmirrored keeps every symmetric body state its own image, and one reflected (a single entry negated) is not
    carried along by the clock's advance.
    """
    assert spec.state is not None
    blocks = spec.state.matrices[:, -2:, -2:]
    eye = np.eye(2)
    kept = [bool(np.allclose(b, eye)) for b in blocks]
    shifted = [bool(np.allclose(b, -eye)) for b in blocks]
    wrong = [g for g in range(1, spec.order) if not (kept[g] or shifted[g])]
    if wrong:
        return [
            f"element {wrong[0]} neither keeps the gait clock nor shifts it by half a period (negates both (cos phi, "
            "sin phi) entries): a wrongly signed clock. Build the group with GroupSpec.with_clock()"
        ]
    if not any(shifted):
        return [
            "no element shifts the gait clock by half a period: a clock left unmirrored keeps every symmetric body "
            "state its own mirror image. Build the group with GroupSpec.with_clock()"
        ]
    return []


#: One element as the check applies it: observation matrix, simulator-state matrix, the action's transformation
Element = tuple[np.ndarray, np.ndarray, Callable[[np.ndarray], np.ndarray]]


def observation_mask(wrapper: gym.Env) -> np.ndarray | None:
    """
    The fixed mask an observation wrapper multiplies observations by (rl_zoo3's ``MaskVelocityWrapper``, whose
    ``mask`` zeroes the velocities of its ``NoVel`` envs), or ``None`` for any other env or wrapper.

    :param wrapper: One env or wrapper of a stack
    """
    mask = getattr(wrapper, "mask", None) if isinstance(wrapper, gym.ObservationWrapper) else None
    return np.asarray(mask, dtype=np.float64).ravel() if isinstance(mask, np.ndarray) else None


def mask_failures(spec: Symmetry, mask: np.ndarray) -> list[str]:
    """
    Why zeroing the observation coordinates where ``mask`` is 0 does not commute with the group (empty if it does):
    each element's observation matrix must map masked coordinates to masked ones and kept ones to kept ones.

    :param spec: The group
    :param mask: The mask, one entry per observation coordinate (0: zeroed)
    """
    if not isinstance(spec, GroupSpec):
        return [f"group '{spec.name}' is a continuous rotation group, whose commuting with an observation mask is not checked"]
    if mask.shape != (spec.obs_dim,):
        return [f"the observation mask has {mask.size} entries, and the observations of group '{spec.name}' {spec.obs_dim}"]
    kept = mask != 0
    for element, matrix in enumerate(spec.obs.matrices):
        if np.abs(matrix[np.ix_(kept, ~kept)]).max(initial=0) > 0 or np.abs(matrix[np.ix_(~kept, kept)]).max(initial=0) > 0:
            return [
                f"the observation mask zeroes coordinates {np.flatnonzero(~kept).tolist()}, and element {element} of "
                f"'{spec.name}' mixes them with unmasked ones: the masked env is not symmetric under it"
            ]
    return []


def _elements(spec: Symmetry, seed: int) -> Callable[[int], list[Element]]:
    """The non-identity elements compared at the i-th sampled state: all of a finite group's, or random rotations."""
    if isinstance(spec, GroupSpec):
        assert spec.state is not None
        fixed: list[Element] = [
            (spec.obs.matrices[g], spec.state.matrices[g], functools.partial(spec.transform_action, g))
            for g in range(1, spec.order)
        ]
        return lambda i: fixed
    assert isinstance(spec, RotationSpec)

    def sampled(i: int) -> list[Element]:
        out: list[Element] = []
        for e in spec.sample_elements(ROTATION_SAMPLES, seed=seed * 100_003 + i):
            act = e["action"]
            move = (lambda a, m=act: np.argmax(m, axis=1)[a]) if spec.action_type == "discrete" else (lambda a, m=act: m @ a)
            out.append((e["observation"], e["simulator-state"], move))
        return out

    return sampled


def _block_of(spec: Symmetry, index: int) -> str:
    """
    Where an observation index is, as the check's message names it: for a group of ``Dict`` observations, its key and
    entry; for a rotation group, the declared block.
    """
    if spec.keys is not None:
        key = next(k for k, block in spec.keys.slices.items() if block.start <= index < block.stop)
        return f", entry {index - spec.keys.slices[key].start} of key '{key}'"
    if not isinstance(spec, RotationSpec):
        return ""
    pair = spec.pair_of(index)
    return f", of the rotating pair {pair}" if pair is not None else ", an entry declared invariant"


@dataclass
class _Gaps:
    """What the comparisons measured: per state (and per element compared there) gaps, movement and rewards."""

    next_gaps: np.ndarray  # (states, elements, obs_dim): |F obs' - obs'_g|
    obs_gaps: np.ndarray  # (states, elements): max |F obs - obs_g| before stepping
    reward_gaps: np.ndarray  # (states, elements)
    term_mismatch: np.ndarray  # (states, elements), bool
    movement: np.ndarray  # (states,): max |obs' - obs|
    rewards: np.ndarray  # (states,)
    next_scale: float  # largest |obs'|


def _measure(
    sim: Simulator, states: list[np.ndarray], actions: list[np.ndarray], elements: Callable[[int], list[Element]], obs_dim: int
) -> _Gaps:
    """Step the simulator from every sampled state and from each of its images, and keep the gaps."""
    n_states, n_other = len(states), len(elements(0))
    gaps = _Gaps(
        np.zeros((n_states, n_other, obs_dim)),
        np.zeros((n_states, n_other)),
        np.zeros((n_states, n_other)),
        np.zeros((n_states, n_other), dtype=bool),
        np.zeros(n_states),
        np.zeros(n_states),
        0.0,
    )
    for i, (state, action) in enumerate(zip(states, actions, strict=True)):
        sim.set_state(state)
        obs = sim.observe()
        next_obs, reward, terminated, _ = sim.step(action)
        gaps.movement[i] = np.max(np.abs(next_obs - obs))
        gaps.rewards[i] = reward
        gaps.next_scale = max(gaps.next_scale, float(np.max(np.abs(next_obs))))
        for k, (obs_matrix, state_matrix, move_action) in enumerate(elements(i)):
            sim.set_state(state_matrix @ state)
            obs_g = sim.observe()
            next_obs_g, reward_g, terminated_g, _ = sim.step(move_action(action))
            gaps.obs_gaps[i, k] = np.max(np.abs(obs_matrix @ obs - obs_g))
            gaps.next_gaps[i, k] = np.abs(obs_matrix @ next_obs - next_obs_g)
            gaps.reward_gaps[i, k] = abs(reward - reward_g)
            gaps.term_mismatch[i, k] = terminated != terminated_g
    return gaps


def _summarised(env_id: str, spec: Symmetry, gaps: _Gaps) -> SymmetryReport:
    """The report's numbers, with the verdict still ``"broken"`` (``_judge`` decides it)."""
    n_states, n_other, obs_dim = gaps.next_gaps.shape
    max_abs_gap = float(gaps.next_gaps.max()) if n_other else 0.0
    mean_movement = float(gaps.movement.mean())
    agreeing = gaps.reward_gaps[~gaps.term_mismatch]
    return SymmetryReport(
        env_id,
        spec.name,
        n_states,
        "broken",
        "",
        max_abs_gap=max_abs_gap,
        max_obs_gap=float(gaps.obs_gaps.max()) if n_other else 0.0,
        movement=mean_movement,
        relative_gap=_ratio(max_abs_gap, mean_movement),
        max_reward_gap=float(gaps.reward_gaps.max()) if n_other else 0.0,
        relative_reward_gap=_ratio(float(agreeing.max()) if agreeing.size else 0.0, float(np.abs(gaps.rewards).mean())),
        termination_mismatches=int(gaps.term_mismatch.sum()),
        n_comparisons=n_states * n_other,
        gap_per_dim=gaps.next_gaps.max(axis=(0, 1)) if n_other else np.zeros(obs_dim),
    )


def _judge(report: SymmetryReport, env_id: str, spec: Symmetry, gaps: _Gaps) -> None:
    """Set the report's verdict and reason from its numbers and the tolerances above."""
    reward_scale = float(np.abs(gaps.rewards).mean())
    exact_tol = EXACT_ATOL * max(1.0, gaps.next_scale)
    if (
        report.max_abs_gap <= exact_tol
        and report.max_obs_gap <= exact_tol
        and report.max_reward_gap <= EXACT_ATOL * max(1.0, reward_scale)
        and report.termination_mismatches == 0
    ):
        report.verdict = "exact"
        report.reason = "the mirrored copy follows the mirrored trajectory up to float round-off"
        return
    failures = []
    if report.relative_gap > APPROX_RTOL:
        worst = int(np.argmax(report.gap_per_dim))
        failures.append(
            f"the mirrored next observation is off by {report.relative_gap:.0%} of one step's movement "
            f"(tolerance {APPROX_RTOL:.0%}; worst in observation dim {worst}{_block_of(spec, worst)})"
        )
    if _ratio(report.max_obs_gap, report.movement) > APPROX_RTOL:
        failures.append(
            f"before stepping, the observation of the mirrored state differs from the mirrored observation by up to "
            f"{report.max_obs_gap:.1e}: the observation and simulator-state matrices disagree"
        )
    mismatches, n_comparisons = report.termination_mismatches, report.n_comparisons
    if mismatches > APPROX_TERMINATION_RATE * n_comparisons:
        failures.append(f"{mismatches}/{n_comparisons} termination flags differ (tolerance {APPROX_TERMINATION_RATE:.0%})")
    if report.relative_reward_gap > APPROX_RTOL:
        failures.append(f"rewards differ by up to {report.max_reward_gap:.1e} (mean |reward| {reward_scale:.1e})")
    if failures:
        report.reason = "; ".join(failures) + f". '{spec.name}' is not a symmetry of {env_id}: check the matrices' signs"
        return
    report.verdict = "approximate"
    report.reason = (
        f"the environment is not exactly symmetric: the mirrored copy drifts by up to {report.max_abs_gap:.1e} per step "
        f"(worst in observation dim {int(np.argmax(report.gap_per_dim))})"
    )


def _check(env: gym.Env, env_id: str, spec: Symmetry, n_states: int, seed: int) -> SymmetryReport:
    assert spec.simulator is not None
    sim = Simulator(env, spec.simulator, spec.state_angles, spec.keys)
    states, actions = _sample(env, sim, n_states, seed)
    if isinstance(spec, GroupSpec):
        assert spec.state is not None  # a GroupSpec has simulator-state matrices exactly when it has a simulator
        state_dim: int | None = spec.state.dim
    else:
        assert isinstance(spec, RotationSpec)
        state_dim = spec.state_dim
    if state_dim != len(states[0]):
        raise ValueError(
            f"group '{spec.name}': simulator-state matrices are {state_dim}x{state_dim}, "
            f"but the {spec.simulator} simulator state of {env_id} has {len(states[0])} entries"
        )
    gaps = _measure(sim, states, actions, _elements(spec, seed), spec.obs_dim)
    report = _summarised(env_id, spec, gaps)
    clock_failures = _clock_failures(spec) if sim.clock is not None and isinstance(spec, GroupSpec) else []
    if clock_failures:
        report.reason = "; ".join(clock_failures)
        return report
    _judge(report, env_id, spec, gaps)
    masks = action_mask_function(env)
    if masks is not None:
        report.mask_mismatches, report.mask_actions, failure = _mask_gaps(sim, masks, states, _elements(spec, seed))
        if failure:
            report.reason = failure if report.verdict != "broken" else f"{failure}; {report.reason}"
            report.verdict = "broken"
    return report


def action_mask_function(env: gym.Env) -> Callable[[], np.ndarray] | None:
    """The env's ``action_masks`` method (on the env or one of its wrappers, as MaskablePPO finds it), or ``None``."""
    try:
        return env.get_wrapper_attr("action_masks")
    except AttributeError:
        return None


def action_mask_failure(env: gym.Env, spec: GroupSpec, n_states: int = 20, seed: int = 0) -> str:
    """
    Why the env's action masks do not commute with the group (empty if they do, or if the env has no masks): the
    mask check of ``check_symmetry`` alone, on ``n_states`` sampled states, without stepping their images.

    :param env: The env (it is reset and left in an arbitrary state)
    :param spec: A group with simulator-state matrices
    :param n_states: Number of sampled states
    :param seed: Seed of the sampling
    """
    masks = action_mask_function(env)
    if masks is None:
        return ""
    assert spec.simulator is not None, "the mask check mirrors simulator states"
    sim = Simulator(env, spec.simulator, spec.state_angles, spec.keys)
    states, _ = _sample(env, sim, n_states, seed)
    return _mask_gaps(sim, masks, states, _elements(spec, seed))[2]


def _mask_gaps(
    sim: Simulator, masks: Callable[[], np.ndarray], states: list[np.ndarray], elements: Callable[[int], list[Element]]
) -> tuple[int, tuple[int, ...], str]:
    """
    Compare the action mask of every sampled state's images with the mask permuted with the actions: an action ``a``
    valid at ``s`` must have its image ``P_g a`` valid at ``S_g s``, and an invalid one an invalid image.

    :return: The comparisons that differ, the actions whose mask differs from their image's, and a message naming the
        first such action (empty when every mask commutes)
    """
    mismatches, failure = 0, ""
    offending: set[int] = set()
    for i, state in enumerate(states):
        sim.set_state(state)
        mask = np.asarray(masks(), dtype=bool).ravel()
        for _, state_matrix, move_action in elements(i):
            sim.set_state(state_matrix @ state)
            mask_g = np.asarray(masks(), dtype=bool).ravel()
            actions = np.arange(mask.size)
            wrong = actions[mask_g[move_action(actions)] != mask]
            if wrong.size == 0:
                continue
            mismatches += 1
            offending.update(int(a) for a in wrong)
            if not failure:
                a = int(wrong[0])
                was, now = ("valid", "masked") if mask[a] else ("masked", "valid")
                failure = (
                    f"the action masks do not commute with the group: at a sampled state action {a} is {was}, and at "
                    f"the state's image its image action {int(move_action(np.array(a)))} is {now} (mask(S_g s) must be "
                    "P_g mask(s): the image of an invalid action must be invalid at the image state)"
                )
    if failure:
        failure += f"; actions whose masks differ from their images': {sorted(offending)}"
    return mismatches, tuple(sorted(offending)), failure

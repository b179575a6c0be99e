"""
The arms of a comparison: their names (``POLICY[=WEIGHT][:GROUP][+clock[=PERIOD]][@WIDTHS]``), what each changes in an
rl_zoo3 YAML entry per algorithm, and the group each is equivariant to or measured against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium as gym

from sb3_equivariant.errors import UserError
from sb3_equivariant.groups import RotationSpec, Symmetry, get_group
from sb3_equivariant.groups.spec import CLOCK_SUFFIX
from sb3_equivariant.wrappers import DEFAULT_PERIOD, GaitClock

OFF_POLICY = {"td3", "ddpg", "sac", "tqc", "dqn", "qrdqn"}
#: Dotted class paths as strings, which ``zoo_train`` imports (the saved config.yml keeps the string: rl_zoo3.enjoy
#: looks for ``HerReplayBuffer`` in it)
REPLAY_BUFFER = "'sb3_equivariant.buffers.SymmetricReplayBuffer'"
ROLLOUT_BUFFER = "'sb3_equivariant.buffers.SymmetricRolloutBuffer'"
PLAIN = {"policy": "'MlpPolicy'"}
#: What each arm changes in the YAML entry, per algorithm (``None``: every algorithm), as rl_zoo3 ``--hyperparams``
#: values (evaluated by rl_zoo3). No arm changes the entry's ``policy_kwargs``: every arm has the same hidden units
#: unless its name asks for others (``parse_arm``).
ARMS: dict[str, dict[str | None, dict[str, str]]] = {
    "EquivMlpPolicy": {None: {"policy": "'EquivMlpPolicy'"}},
    "MlpPolicy": {None: PLAIN},
    "augmented": {
        **{algo: {**PLAIN, "rollout_buffer_class": ROLLOUT_BUFFER} for algo in ("ppo", "a2c")},
        **{algo: {**PLAIN, "replay_buffer_class": REPLAY_BUFFER} for algo in sorted(OFF_POLICY)},
    },
    "mirror-loss": {algo: {"policy": "'MirrorLossMlpPolicy'"} for algo in ("ppo", "a2c", "sac")},
    "relaxed": {algo: {"policy": "'RelaxedEquivMlpPolicy'"} for algo in ("ppo", "a2c", "sac", "td3", "ddpg")},
}
#: The arms whose policy is equivariant to a group (``:GROUP`` chooses it)
EQUIVARIANT_ARMS = ("EquivMlpPolicy", "relaxed")
#: What an arm's ``+clock`` adds to the env (rl_zoo3's ``env_wrapper``)
GAIT_CLOCK = "sb3_equivariant.wrappers.GaitClock"


@dataclass(frozen=True)
class Arm:
    """
    One arm of a comparison, from its name ``POLICY[=WEIGHT][:GROUP][+clock[=PERIOD]][@WIDTHS]``, e.g.
    ``EquivMlpPolicy:Reacher-v5/C8``, ``EquivMlpPolicy@96x96``, ``MlpPolicy+clock``, ``relaxed=0.1+clock=1.2``.

    :param policy: One of ``ARMS``
    :param group: The group name (``""``: the env's); equivariant arms only
    :param widths: Hidden layer widths (``None``: the YAML entry's)
    :param clock: The ``GaitClock`` period in seconds, ``0`` for the default one, ``None`` for no clock
    :param weight: The relaxed arm's ``relaxed_weight`` (``None``: the default)
    """

    policy: str
    group: str = ""
    widths: tuple[int, ...] | None = None
    clock: float | None = None
    weight: float | None = None


def _number(arm: str, text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not math.isfinite(value) or value < 0:
        raise UserError(f"arm {arm!r}: {what} must be a number >= 0, not {text!r}")
    return value


def _check_policy(arm: str, policy: str, group: str, weighted: bool) -> None:
    """An arm's policy is one of ``ARMS``, and takes the group and weight the arm gives it."""
    if policy not in ARMS:
        raise UserError(
            f"unknown arm {arm!r}; choose among {', '.join(ARMS)}, with :GROUP ({', '.join(EQUIVARIANT_ARMS)}), "
            "+clock[=PERIOD] or @WIDTHS"
        )
    if group and policy not in EQUIVARIANT_ARMS:
        raise UserError(f"arm {arm!r}: only {' and '.join(EQUIVARIANT_ARMS)} arms take a group")
    if weighted and policy != "relaxed":
        raise UserError(f"arm {arm!r}: only the relaxed arm takes a weight (relaxed=WEIGHT)")


def _clock(arm: str, policy: str, text: str) -> float:
    """The period of an arm's ``+clock`` (the text after it): ``0`` for the default one."""
    if text and not text.startswith("="):
        raise UserError(f"arm {arm!r}: write +clock or +clock=PERIOD (seconds), e.g. {policy}+clock=0.8")
    clock = _number(arm, text[1:], "the clock period") if text else 0.0
    if text and clock == 0:
        raise UserError(f"arm {arm!r}: the clock period must be positive")
    return clock


def _widths(arm: str, policy: str, text: str) -> tuple[int, ...]:
    """An arm's ``@WIDTHS``: hidden layer units joined by ``x``."""
    parts = text.split("x")
    if not all(w.isascii() and w.isdigit() and int(w) > 0 for w in parts):
        raise UserError(f"arm {arm!r}: @WIDTHS are the hidden layers' units joined by x, e.g. {policy}@96x96")
    return tuple(int(w) for w in parts)


def parse_arm(arm: str) -> Arm:
    """
    An arm's parts (see ``Arm``).

    :param arm: The arm
    :raises UserError: for an unknown policy, a group or weight on an arm that takes none, or malformed numbers
    """
    name, at, widths_text = arm.partition("@")
    name, plus, clock_text = name.partition("+clock")
    policy, _, group = name.partition(":")
    policy, equals, weight_text = policy.partition("=")
    _check_policy(arm, policy, group, bool(equals))
    clock = _clock(arm, policy, clock_text) if plus else None
    widths = _widths(arm, policy, widths_text) if at else None
    weight = _weight(arm, weight_text) if equals else None
    return Arm(policy, group, widths, clock, weight)


def _weight(arm: str, text: str) -> float:
    """The relaxed arm's weight, within the bounds the network takes."""
    from sb3_equivariant.nn.relaxed import check_relaxed_weight

    try:
        return check_relaxed_weight(_number(arm, text, "the weight"))
    except UserError:
        raise
    except ValueError as error:
        raise UserError(f"arm {arm!r}: {error}") from None


def _wrappers(entry: dict) -> list:
    """The YAML entry's ``env_wrapper`` as a list."""
    wrappers = entry.get("env_wrapper")
    if wrappers is None:
        return []
    return list(wrappers) if isinstance(wrappers, list) else [wrappers]


def _group_name(arm: Arm, env_id: str = "") -> str:
    """The registry name of the group an arm works with: its own (its ``:GROUP``) or the env's, with its clock."""
    return (arm.group or env_id) + (CLOCK_SUFFIX if arm.clock is not None else "")


def check_arm(arm: str, algo: str) -> tuple[Arm, dict[str, str]]:
    """
    An arm's parts and the changes of its policy's form for an algorithm (before the arm's own group, widths, weight
    and clock are added).

    :param arm: The arm (see ``parse_arm``)
    :param algo: rl_zoo3 algorithm name
    :raises UserError: for an unknown or malformed arm, a ``:GROUP`` not registered, or an arm the algorithm has no
        form of
    """
    parsed = parse_arm(arm)
    forms = ARMS[parsed.policy]
    form = forms.get(algo, forms.get(None))
    if form is None:
        raise UserError(f"the {parsed.policy} arm is for {', '.join(f for f in forms if f)} only, not {algo}")
    if parsed.group:
        try:
            get_group(_group_name(parsed))
        except KeyError as error:
            raise UserError(f"arm {arm}: {error.args[0]}") from None
    return parsed, form


def arm_changes(arm: str, entry: dict, algo: str) -> dict[str, str]:
    """
    What an arm changes in a YAML entry for an algorithm. An arm is one of ``ARMS``: ``EquivMlpPolicy``,
    ``MlpPolicy``, ``augmented`` (``MlpPolicy`` trained on every transition and its group images: through
    ``SymmetricRolloutBuffer`` for PPO and A2C, ``SymmetricReplayBuffer`` off-policy), ``mirror-loss``
    (``MirrorLossMlpPolicy``: PPO, A2C, SAC), ``relaxed`` (``RelaxedEquivMlpPolicy``: PPO, A2C, SAC, TD3, DDPG;
    ``relaxed=W`` for ``relaxed_weight=W``); with ``:GROUP`` for an equivariant policy with the registered group
    GROUP (e.g. ``EquivMlpPolicy:Reacher-v5/C8``), ``+clock`` for a ``GaitClock`` on the env (``+clock=PERIOD`` for
    another period; every arm's group is then the env's with the clock) and ``@WIDTHS`` for other hidden units than
    the entry's, the same for every network (e.g. ``EquivMlpPolicy@96x96``: about the parameters of a 64 x 64 plain
    network for a mirror), added to the entry's ``policy_kwargs``.

    :param arm: The arm (see ``parse_arm``)
    :param entry: The env's YAML entry
    :param algo: rl_zoo3 algorithm name
    :raises UserError: as ``check_arm``
    """
    parsed, form = check_arm(arm, algo)
    changes = dict(form)
    added: dict[str, object] = {}
    if parsed.group:
        added["group"] = _group_name(parsed)
    if parsed.widths:
        added["net_arch"] = list(parsed.widths)
    if parsed.weight is not None:
        added["relaxed_weight"] = parsed.weight
    if parsed.clock is not None:
        clock = {GAIT_CLOCK: {"period": parsed.clock or DEFAULT_PERIOD}}  # the default kept: it may change
        changes["env_wrapper"] = repr([*_wrappers(entry), clock])
    if added:
        kwargs = entry.get("policy_kwargs") or "dict()"
        changes["policy_kwargs"] = f"{{**{kwargs}, **{added!r}}}"
    return changes


def arm_group(arm: str, env_id: str) -> Symmetry | None:
    """The group an arm's policy is equivariant to (``None`` for plain policies)."""
    parsed = parse_arm(arm)
    return get_group(_group_name(parsed, env_id)) if parsed.policy in EQUIVARIANT_ARMS else None


def measured_group(arm: str, env_id: str) -> str | None:
    """
    The name of the group an arm's training uses or is measured against (its policy's or its buffer's, else the
    env's); ``None`` for a plain arm on an env without a group, which has nothing to be measured against.
    """
    parsed = parse_arm(arm)
    name = _group_name(parsed, env_id)
    if parsed.policy != "MlpPolicy":
        return name
    try:
        get_group(name)
    except KeyError:
        return None
    return name


def check_arm_groups(arms: list[str], env_id: str) -> None:
    """
    ``UserError`` for an arm whose group is unknown or does not fit the env's spaces (with the arm's clock), whose
    hidden units are not multiples of its group's order, or whose clock the env cannot drive (no ``dt``), so that it is
    refused before anything is created. Plain arms need no group.

    :param arms: The arms
    :param env_id: The env id
    """
    for arm in arms:
        parsed = parse_arm(arm)
        if parsed.clock is not None:
            _check_clock(arm, parsed, env_id)
        if parsed.policy == "MlpPolicy":
            continue
        name = _group_name(parsed, env_id)
        try:
            group = get_group(name)
        except KeyError:
            raise UserError(
                f"arm {arm} needs a symmetry group, and none is registered as '{name}' (see "
                "sb3_equivariant.list_groups()): use a plain arm (MlpPolicy) or register one"
            ) from None
        if isinstance(group, RotationSpec) and parsed.policy != "EquivMlpPolicy":
            raise UserError(
                f"arm {arm}: '{name}' is the continuous rotation group {group.group_name}, which only EquivMlpPolicy "
                "arms take; use a finite group (such as 'Reacher-v5/C4') for this arm"
            )
        env = gym.make(env_id)
        try:
            env = GaitClock(env) if parsed.clock is not None else env
            group.check_spaces(env.observation_space, env.action_space)
        except ValueError as error:
            raise UserError(f"arm {arm}: {error}") from None
        finally:
            env.close()
        if parsed.policy in EQUIVARIANT_ARMS:
            _check_widths(arm, parsed, group)


def _check_clock(arm: str, parsed: Arm, env_id: str) -> None:
    """``UserError`` for a clock the env cannot drive: a gait clock advances by the env's ``dt`` every step."""
    env = gym.make(env_id)
    try:
        if getattr(env.unwrapped, "dt", None) is None:
            raise UserError(
                f"arm {arm}: a gait clock advances by the env's dt (seconds per step), and {env_id} has no dt: drop "
                "+clock, or compare on an env that has one (MuJoCo's)"
            )
        GaitClock(env, period=parsed.clock or DEFAULT_PERIOD)
    except ValueError as error:
        raise UserError(f"arm {arm}: {error}") from None
    finally:
        env.close()


def _check_widths(arm: str, parsed: Arm, group: Symmetry) -> None:
    """``UserError`` for ``@WIDTHS`` that are not multiples of the order of the group the networks are equivariant to."""
    finite = group.network_group  # a rotation group's networks: on the canonical frame
    order = finite.order
    wrong = [w for w in parsed.widths or () if w % order]
    if wrong:
        fixed = "x".join(str(max(order, round(w / order) * order)) for w in parsed.widths or ())
        raise UserError(
            f"arm {arm}: {wrong[0]} is not a multiple of the order {order} of group '{finite.name}': the hidden units of "
            f"an equivariant network are channels of the group's regular representation ({order} units each); use e.g. "
            f"{arm.partition('@')[0]}@{fixed}"
        )

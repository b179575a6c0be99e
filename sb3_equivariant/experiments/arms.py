"""
The arms of a comparison. Each kind of arm is one registered ``ArmKind`` (``ARMS``): its name, the policy it trains
(and whether through the algorithm's symmetric buffer), the options its name takes, whether it needs a group, and the
one line that describes it in ``compare --help``, in ``compare``'s docstring and on the Comparing agents page. An arm's
name (``KIND[=WEIGHT][:GROUP][+clock[=PERIOD]][@WIDTHS]``) is parsed once into an ``Arm``, which gives what it changes
in an rl_zoo3 YAML entry per algorithm (``arm_changes``, from the algorithm's entry in ``sb3_equivariant.algorithms``)
and the group it is equivariant to or measured against.
"""

from __future__ import annotations

import ast
import difflib
import math
from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym

from sb3_equivariant.algorithms import ALGORITHMS, PLAIN_POLICY, Algorithm
from sb3_equivariant.errors import UserError
from sb3_equivariant.groups import RotationSpec, Symmetry, find_group, list_groups
from sb3_equivariant.groups.maze import no_maze_group
from sb3_equivariant.groups.spec import CLOCK_SUFFIX
from sb3_equivariant.wrappers import DEFAULT_PERIOD, GaitClock

#: What an arm's ``+clock`` adds to the env (rl_zoo3's ``env_wrapper``)
GAIT_CLOCK = "sb3_equivariant.wrappers.GaitClock"
#: The policy names for ``Dict`` observations, by those for flat ones: what the arms train with an entry whose policy
#: is ``MultiInputPolicy``
MULTI_INPUT = {
    PLAIN_POLICY: "MultiInputPolicy",
    "EquivMlpPolicy": "EquivMultiInputPolicy",
    "MirrorLossMlpPolicy": "MirrorLossMultiInputPolicy",
}
#: The policy names for images, by those for flat ones: what the arms train with an entry whose policy is
#: ``EquivCnnPolicy`` or ``CnnPolicy``
CNN = {PLAIN_POLICY: "CnnPolicy", "EquivMlpPolicy": "EquivCnnPolicy"}
#: The features extractor of the plain image arms, as rl_zoo3 evaluates ``policy_kwargs``: ``EquivCnnExtractor``
#: without a group, the plain CNN of the equivariant arm's layers (SB3's ``NatureCNN`` does not fit small views)
PLAIN_CNN_EXTRACTOR = "__import__('sb3_equivariant.policies.cnn_features', fromlist=['EquivCnnExtractor']).EquivCnnExtractor"
#: The ``augmented`` arm's buffer for an entry that trains through ``HerReplayBuffer``
SYMMETRIC_HER = "sb3_equivariant.buffers.SymmetricHerReplayBuffer"


def _relaxed_weight(weight: float) -> float:
    """A relaxed policy's ``relaxed_weight``, within the bounds the network takes (``ValueError`` otherwise)."""
    from sb3_equivariant.nn.relaxed import check_relaxed_weight

    return check_relaxed_weight(weight)


@dataclass(frozen=True)
class ArmKind:
    """
    One kind of arm of a comparison, as ``ARMS`` registers it.

    :param name: Its name, the first part of an arm's name (``relaxed``)
    :param description: One line on what it trains, for the help, the docstring and the docs
    :param policy: The policy name it trains with (``MlpPolicy``: the algorithm's own, which every algorithm has); an
        algorithm whose entry in ``sb3_equivariant.algorithms`` has no such policy has no form of the arm
    :param augmented: Trained on every transition and its group images, through the algorithm's symmetric buffer
        (``Algorithm.symmetric_buffer``)
    :param equivariant: Its policy is equivariant to a group: it takes ``:GROUP``, and its ``@WIDTHS`` are multiples of
        the group's order
    :param rotations: It takes a continuous rotation group (SO(2), O(2))
    :param weight: The ``policy_kwargs`` key its ``=WEIGHT`` sets (``None``: it takes no weight)
    :param check_weight: The weight as the policy takes it (``ValueError`` for one it does not)
    :param needs_group: It trains with a group or is measured against one, so that the env must have one
    """

    name: str
    description: str
    policy: str
    augmented: bool = False
    equivariant: bool = False
    rotations: bool = False
    weight: str | None = None
    check_weight: Callable[[float], float] | None = None
    needs_group: bool = True

    def form(self, algo: str) -> dict[str, str] | None:
        """
        What the arm sets in a YAML entry for an algorithm, as rl_zoo3 ``--hyperparams`` values (its policy, its
        buffer class); ``None`` if the algorithm has no form of it. The plain policy is every algorithm's.

        :param algo: rl_zoo3 algorithm name
        """
        algorithm = ALGORITHMS.get(algo)
        if algorithm is None:
            return {"policy": repr(PLAIN_POLICY)} if self.policy == PLAIN_POLICY and not self.augmented else None
        return self._form(algorithm)

    def _form(self, algorithm: Algorithm) -> dict[str, str] | None:
        if not algorithm.takes(self.policy) or (self.augmented and not algorithm.has_buffer):
            return None
        changes = {"policy": repr(algorithm.spelt(self.policy))}
        if self.augmented:
            # a string, which zoo_train imports: the saved config.yml keeps the string (rl_zoo3.enjoy reads it back)
            changes[algorithm.buffer_option] = repr(algorithm.symmetric_buffer)
        return changes

    def algorithms(self) -> list[str]:
        """The registered algorithms that have a form of the arm, in the registry's order."""
        return [name for name, algorithm in ALGORITHMS.items() if self._form(algorithm) is not None]

    def spellings(self) -> list[str]:
        """How its name is written with the options it takes (``relaxed``, ``relaxed=WEIGHT``, ``relaxed:GROUP``)."""
        return (
            [self.name] + [f"{self.name}={o}" for o in ("WEIGHT",) if self.weight] + [f"{self.name}:GROUP"] * self.equivariant
        )

    def summary(self) -> str:
        """Its description and the algorithms it is for (all registered ones: none named)."""
        algorithms = self.algorithms()
        return self.description + ("" if len(algorithms) == len(ALGORITHMS) else f" ({', '.join(algorithms)} only)")


def _arms(*kinds: ArmKind) -> dict[str, ArmKind]:
    return {kind.name: kind for kind in kinds}


#: The kinds of arm by name, in the order the help and the docs list them. No arm changes the entry's
#: ``policy_kwargs``: every arm has the same hidden units unless its name asks for others (``@WIDTHS``).
ARMS: dict[str, ArmKind] = _arms(
    ArmKind("EquivMlpPolicy", "the exactly equivariant policy, with the env's group or the registered group GROUP",
            "EquivMlpPolicy", equivariant=True, rotations=True),
    ArmKind("MlpPolicy", "the plain policy", PLAIN_POLICY, needs_group=False),
    ArmKind("augmented", "MlpPolicy trained on every transition and its group images, through SymmetricRolloutBuffer "
            "on-policy, SymmetricReplayBuffer off-policy and SymmetricRecurrentRolloutBuffer for RecurrentPPO (its "
            "sequences mirrored whole)", PLAIN_POLICY, augmented=True),
    ArmKind("mirror-loss", "MirrorLossMlpPolicy, plain networks with a mirror loss", "MirrorLossMlpPolicy"),
    ArmKind("relaxed", "RelaxedEquivMlpPolicy, the equivariant policy with a free residual pathway, relaxed_weight=WEIGHT",
            "RelaxedEquivMlpPolicy", equivariant=True, weight="relaxed_weight", check_weight=_relaxed_weight),
)  # fmt: skip


def register_arm(kind: ArmKind, overwrite: bool = False) -> None:
    """
    Register a kind of arm, so that comparisons take it by its name (listed after the built-in ones).

    :param kind: The kind
    :param overwrite: Replace a kind of the same name instead of raising
    :raises ValueError: for a name taken (without ``overwrite``), or one the arm grammar cannot parse back
    """
    if kind.name in ARMS and not overwrite:
        raise ValueError(f"an arm is already registered as {kind.name!r}; pass overwrite=True to replace it")
    if not kind.name or any(c in kind.name for c in "=:+@,"):
        raise ValueError(f"arm name {kind.name!r}: write it without = : + @ or , (they start the options of an arm)")
    ARMS[kind.name] = kind


def _takers(what: Callable[[ArmKind], object]) -> list[str]:
    """The names of the kinds of arm that take an option."""
    return [kind.name for kind in ARMS.values() if what(kind)]


@dataclass(frozen=True)
class Arm:
    """
    One arm of a comparison, from its name ``KIND[=WEIGHT][:GROUP][+clock[=PERIOD]][@WIDTHS]``, e.g.
    ``EquivMlpPolicy:Reacher-v5/C8``, ``EquivMlpPolicy@96x96``, ``MlpPolicy+clock``, ``relaxed=0.1+clock=1.2``.

    :param name: The arm's name as given (its runs' folder, its row in the summary)
    :param kind: Its kind, one of ``ARMS``
    :param group: The group name (``""``: the env's); equivariant arms only
    :param widths: Hidden layer widths (``None``: the YAML entry's)
    :param clock: The ``GaitClock`` period in seconds, ``0`` for the default one, ``None`` for no clock
    :param weight: The weight of a kind that takes one (``None``: the default)
    """

    name: str
    kind: ArmKind
    group: str = ""
    widths: tuple[int, ...] | None = None
    clock: float | None = None
    weight: float | None = None

    def group_name(self, env_id: str = "") -> str:
        """The registry name of the group the arm works with: its own (its ``:GROUP``) or the env's, with its clock."""
        return (self.group or env_id) + (CLOCK_SUFFIX if self.clock is not None else "")


def _number(arm: str, text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not math.isfinite(value) or value < 0:
        raise UserError(f"arm {arm!r}: {what} must be a number >= 0, not {text!r}")
    return value


def _kind(arm: str, name: str, group: str, weighted: bool) -> ArmKind:
    """An arm's kind, one of ``ARMS``, that takes the group and weight the arm gives it."""
    kind = ARMS.get(name)
    if kind is None:
        raise UserError(
            f"unknown arm {arm!r}; choose among {', '.join(ARMS)}, with :GROUP ({', '.join(_takers(lambda k: k.equivariant))}"
            "), +clock[=PERIOD] or @WIDTHS"
        )
    if group and not kind.equivariant:
        raise UserError(f"arm {arm!r}: only {' and '.join(_takers(lambda k: k.equivariant))} arms take a group")
    if weighted and not kind.weight:
        weighted_kinds = _takers(lambda k: k.weight)
        takes = "arm takes" if len(weighted_kinds) == 1 else "arms take"
        spelt = ", ".join(f"{k}=WEIGHT" for k in weighted_kinds)
        raise UserError(f"arm {arm!r}: only the {' and '.join(weighted_kinds)} {takes} a weight ({spelt})")
    return kind


def _clock(arm: str, kind_name: str, text: str) -> float:
    """The period of an arm's ``+clock`` (the text after it): ``0`` for the default one."""
    if text and not text.startswith("="):
        raise UserError(f"arm {arm!r}: write +clock or +clock=PERIOD (seconds), e.g. {kind_name}+clock=0.8")
    clock = _number(arm, text[1:], "the clock period") if text else 0.0
    if text and clock == 0:
        raise UserError(f"arm {arm!r}: the clock period must be positive")
    return clock


def _widths(arm: str, kind_name: str, text: str) -> tuple[int, ...]:
    """An arm's ``@WIDTHS``: hidden layer units joined by ``x``."""
    parts = text.split("x")
    if not all(w.isascii() and w.isdigit() and int(w) > 0 for w in parts):
        raise UserError(f"arm {arm!r}: @WIDTHS are the hidden layers' units joined by x, e.g. {kind_name}@96x96")
    return tuple(int(w) for w in parts)


def _weight(arm: str, kind: ArmKind, text: str) -> float:
    """An arm's ``=WEIGHT``, within the bounds its policy takes."""
    weight = _number(arm, text, "the weight")
    try:
        return kind.check_weight(weight) if kind.check_weight is not None else weight
    except UserError:
        raise
    except ValueError as error:
        raise UserError(f"arm {arm!r}: {error}") from None


def parse_arm(arm: str) -> Arm:
    """
    An arm's parts (see ``Arm``).

    :param arm: The arm's name
    :raises UserError: for an unknown kind, a group or weight on an arm that takes none, or malformed numbers
    """
    name, at, widths_text = arm.partition("@")
    name, plus, clock_text = name.partition("+clock")
    kind_name, _, group = name.partition(":")
    kind_name, equals, weight_text = kind_name.partition("=")
    kind = _kind(arm, kind_name, group, bool(equals))
    clock = _clock(arm, kind_name, clock_text) if plus else None
    widths = _widths(arm, kind_name, widths_text) if at else None
    weight = _weight(arm, kind, weight_text) if equals else None
    return Arm(arm, kind, group, widths, clock, weight)


def as_arm(arm: str | Arm) -> Arm:
    """An arm as parsed: an ``Arm`` as it is, a name parsed (``parse_arm``)."""
    return arm if isinstance(arm, Arm) else parse_arm(arm)


def _wrappers(entry: dict) -> list:
    """The YAML entry's ``env_wrapper`` as a list."""
    wrappers = entry.get("env_wrapper")
    if wrappers is None:
        return []
    return list(wrappers) if isinstance(wrappers, list) else [wrappers]


def arm_form(arm: str | Arm, algo: str) -> dict[str, str]:
    """
    What an arm's kind sets in a YAML entry for an algorithm (before the arm's own group, widths, weight and clock
    are added), once its ``:GROUP`` is known to be registered.

    :param arm: The arm (an ``Arm``, or its name for ``parse_arm``)
    :param algo: rl_zoo3 algorithm name
    :raises UserError: for an unknown or malformed arm, a ``:GROUP`` not registered, or an arm the algorithm has no
        form of
    """
    arm = as_arm(arm)
    form = arm.kind.form(algo)
    if form is None:
        raise UserError(f"the {arm.kind.name} arm is for {', '.join(arm.kind.algorithms())} only, not {algo}")
    if arm.group and find_group(arm.group_name()) is None:
        close = difflib.get_close_matches(arm.group_name(), list_groups(), n=3)
        hint = f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""
        raise UserError(
            f"arm {arm.name}: no symmetry group is registered for '{arm.group_name()}'{hint}; see "
            "sb3_equivariant.list_groups(), or register one with register_group"
        )
    return form


def arm_changes(arm: str | Arm, entry: dict, algo: str) -> dict[str, str]:
    """
    What an arm changes in a YAML entry for an algorithm: its kind's form (``ArmKind.form``: the policy, and for
    ``augmented`` the algorithm's symmetric buffer), with ``:GROUP`` an equivariant policy's registered group GROUP
    (e.g. ``EquivMlpPolicy:Reacher-v5/C8``), ``=WEIGHT`` the kind's weight (``relaxed=W``: ``relaxed_weight=W``),
    ``+clock`` a ``GaitClock`` on the env (``+clock=PERIOD`` for another period; every arm's group is then the env's
    with the clock) and ``@WIDTHS`` other hidden units than the entry's, the same for every network (e.g.
    ``EquivMlpPolicy@96x96``: about the parameters of a 64 x 64 plain network for a mirror), added to the entry's
    ``policy_kwargs``.

    :param arm: The arm (an ``Arm``, or its name for ``parse_arm``)
    :param entry: The env's YAML entry
    :param algo: rl_zoo3 algorithm name
    :raises UserError: as ``arm_form``
    """
    arm = as_arm(arm)
    changes = dict(arm_form(arm, algo))
    if entry.get("policy") in MULTI_INPUT.values():
        changes = _multi_input(arm, changes, entry, algo)
    added: dict[str, object] = {}
    expressions = []  # policy_kwargs entries written as rl_zoo3 evaluates them
    if entry.get("policy") in CNN.values():
        changes["policy"] = repr(_image_policy(arm, changes, entry, algo))
        if changes["policy"] == repr(CNN[PLAIN_POLICY]):
            expressions.append(f"'features_extractor_class': {PLAIN_CNN_EXTRACTOR}")
    if arm.group:
        added["group"] = arm.group_name()
    if arm.widths:
        added["net_arch"] = list(arm.widths)
    if arm.weight is not None and arm.kind.weight:
        added[arm.kind.weight] = arm.weight
    if arm.clock is not None:
        clock = {GAIT_CLOCK: {"period": arm.clock or DEFAULT_PERIOD}}  # the default kept: it may change
        changes["env_wrapper"] = repr([*_wrappers(entry), clock])
    if added or expressions:
        kwargs = entry.get("policy_kwargs") or "dict()"
        changes["policy_kwargs"] = "{" + ", ".join([f"**{kwargs}", *expressions] + [f"**{added!r}"] * bool(added)) + "}"
    return changes


def _image_policy(arm: Arm, changes: dict[str, str], entry: dict, algo: str) -> str:
    """
    An arm's policy for an entry whose policy is one for images (``CnnPolicy``, ``EquivCnnPolicy``): ``CNN``'s, for the
    arms that have one (``UserError`` for the others).
    """
    policy = ast.literal_eval(changes["policy"])
    image_policy = CNN.get(policy)
    algorithm = ALGORITHMS.get(algo)
    if image_policy is None or (algorithm is not None and policy != PLAIN_POLICY and not algorithm.takes(image_policy)):
        raise UserError(
            f"arm {arm.name}: the entry's env has image observations (policy {entry['policy']}), and {algo} has no form "
            f"of {policy} for them; the arms for images are EquivMlpPolicy, MlpPolicy and augmented"
        )
    return image_policy


def _multi_input(arm: Arm, changes: dict[str, str], entry: dict, algo: str) -> dict[str, str]:
    """
    An arm's changes for an entry whose policy is one for ``Dict`` observations (``MultiInputPolicy``,
    ``EquivMultiInputPolicy``): the
    policies for ``Dict`` observations (``MULTI_INPUT``), and for ``augmented`` symmetric HER with an entry that trains
    through ``HerReplayBuffer`` (``UserError`` for an arm without such a form).
    """
    policy = ast.literal_eval(changes["policy"])
    algorithm = ALGORITHMS.get(algo)
    dict_policy = MULTI_INPUT.get(policy)
    own = policy == PLAIN_POLICY  # every algorithm has SB3's MultiInputPolicy
    if dict_policy is None or (algorithm is not None and not own and not algorithm.takes(dict_policy)):
        raise UserError(
            f"arm {arm.name}: the entry's env has Dict observations (policy {entry['policy']}), and {algo} has no form of "
            f"{policy} for them; the arms for Dict observations are EquivMlpPolicy, MlpPolicy, mirror-loss and (with HER) "
            "augmented"
        )
    changes["policy"] = repr(dict_policy)
    if arm.kind.augmented:
        if "HerReplayBuffer" not in str(entry.get("replay_buffer_class", "")):
            raise UserError(
                f"arm {arm.name}: with Dict observations the augmented arm is symmetric HER, for an entry that trains "
                "through HerReplayBuffer (replay_buffer_class); this one does not"
            )
        changes["replay_buffer_class"] = repr(SYMMETRIC_HER)
    return changes


def arm_group(arm: str | Arm, env_id: str) -> Symmetry | None:
    """The group an arm's policy is equivariant to (``None`` for plain policies)."""
    arm = as_arm(arm)
    return find_group(arm.group_name(env_id)) if arm.kind.equivariant else None


def measured_group(arm: str | Arm, env_id: str) -> str | None:
    """
    The name of the group an arm's training uses or is measured against (its policy's or its buffer's, else the
    env's); ``None`` for an arm that needs no group (``MlpPolicy``) on an env without one: it has nothing to be
    measured against.
    """
    arm = as_arm(arm)
    name = arm.group_name(env_id)
    return name if arm.kind.needs_group or find_group(name) is not None else None


def check_arm_groups(arms: list[Arm] | list[str], env_id: str, entry: dict | None = None) -> None:
    """
    ``UserError`` for an arm whose group is unknown or does not fit the env's spaces (with the entry's ``env_wrapper``
    and the arm's clock), whose hidden units are not multiples of its group's order, or whose clock the env cannot
    drive (no ``dt``), so that it is refused before anything is created. Arms that need no group (``MlpPolicy``) are
    not checked for one.

    :param arms: The arms (``Arm``, or names for ``parse_arm``)
    :param env_id: The env id
    :param entry: The env's YAML entry (its ``env_wrapper`` wraps the env checked)
    """
    for arm in map(as_arm, arms):
        if arm.clock is not None:
            _check_clock(arm, env_id)
        if not arm.kind.needs_group:
            continue
        name = arm.group_name(env_id)
        group = find_group(name)
        if group is None:
            why = no_maze_group(name)
            raise UserError(
                f"arm {arm.name} needs a symmetry group, and "
                + (f"{why}" if why else f"none is registered as '{name}' (see sb3_equivariant.list_groups())")
                + ": use a plain arm (MlpPolicy) or register one"
            )
        if isinstance(group, RotationSpec) and not arm.kind.rotations:
            raise UserError(
                f"arm {arm.name}: '{name}' is the continuous rotation group {group.group_name}, which only "
                f"{' and '.join(_takers(lambda k: k.rotations))} arms take; use a finite group (such as 'Reacher-v5/C4') "
                "for this arm"
            )
        _check_spaces(arm, group, env_id, entry or {})
        if arm.kind.equivariant:
            _check_widths(arm.name, arm, group)


def _check_spaces(arm: Arm, group: Symmetry, env_id: str, entry: dict) -> None:
    """``UserError`` for a group that does not fit the env's spaces (with the entry's wrappers and the arm's clock)."""
    from rl_zoo3.utils import get_wrapper_class

    wrapper = get_wrapper_class(entry) if entry.get("env_wrapper") else None
    env = gym.make(env_id)
    try:
        env = wrapper(env) if wrapper is not None else env
        env = GaitClock(env) if arm.clock is not None else env
        group.check_spaces(env.observation_space, env.action_space)
    except ValueError as error:
        raise UserError(f"arm {arm.name}: {error}") from None
    finally:
        env.close()


def _check_clock(parsed: Arm, env_id: str) -> None:
    """``UserError`` for a clock the env cannot drive: a gait clock advances by the env's ``dt`` every step."""
    arm = parsed.name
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


#: The options every arm takes, after those of its kind, as the docs table lists them
COMMON_OPTIONS = (
    ("`ARM+clock`, `ARM+clock=PERIOD`", "any arm on a `GaitClock` (default period 0.8 s), e.g. `MlpPolicy+clock`, "
     "`augmented+clock=0.4`"),
    ("`ARM@WIDTHS`", "any arm with other hidden units for every network, e.g. `EquivMlpPolicy@96x96`"),
)  # fmt: skip


def arms_help() -> str:
    """The kinds of arm for ``compare --help``: how each is written, what it is and the algorithms it is for."""
    return "; ".join(f"{' or '.join(kind.spellings())}: {kind.summary()}" for kind in ARMS.values())


def arms_docstring() -> str:
    """The kinds of arm for ``compare``'s docstring."""
    return "; ".join(f"``{kind.name}``: {kind.summary()}" for kind in ARMS.values())


def arms_table() -> str:
    """The kinds of arm and the options of every arm as the Markdown table of the Comparing agents page."""
    rows = [(", ".join(f"`{s}`" for s in kind.spellings()), kind.summary()) for kind in ARMS.values()]
    return "\n".join(["| arm | is |", "|---|---|", *(f"| {arm} | {what} |" for arm, what in (*rows, *COMMON_OPTIONS))]) + "\n"

"""
How an SB3 component (a policy, a buffer, a normaliser, a measurement) finds its group: ``component_group``, the one
resolver each calls once. SB3 builds policies and buffers in the algorithm's ``_setup_model`` without passing the
algorithm; ``observe_setup`` makes an algorithm class's ``_setup_model`` run with the algorithm as the one being set
up (``constructing_algorithm``), for its env and for the groups its model file restored.

A model file keeps its components' groups where SB3 keeps a model's own data: the algorithm attribute
``GROUP_RECORDS`` (JSON in the file's ``data``), which ``BaseAlgorithm.load`` restores before it calls
``_setup_model``. The policy's state dict holds only floating-point tensors, and the algorithm's ``policy_kwargs``
stay as the user gave them (so ``load(path, policy_kwargs=<as trained>)`` is accepted). Files written before
``GROUP_RECORDS`` kept the policy's group in its state dict (``LEGACY_RECORD_KEY``); ``observe_load`` makes ``load``
pass it on as ``GROUP_RECORDS`` (a keyword argument of ``load`` sets a model attribute before ``_setup_model``).
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import zipfile
from collections.abc import Iterator
from contextvars import ContextVar
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch as th

from sb3_equivariant.groups import GroupLike, GroupRecord, Symmetry, resolve_group
from sb3_equivariant.groups.registry import FIX

if TYPE_CHECKING:  # SB3 is imported where it is used: its import registers the policies, which import this module
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.vec_env import VecEnv

#: The algorithm attribute holding the groups of its components, by the attribute holding their keyword arguments
#: (``"policy_kwargs"``): what ``save`` writes to a model file and ``load`` restores before building the policy
GROUP_RECORDS = "equivariant_group_records"
#: Where files written before ``GROUP_RECORDS`` keep the policy's group: a uint8 buffer of the policy's state dict
LEGACY_RECORD_KEY = "group_record"
_SETTING_UP: ContextVar[BaseAlgorithm | None] = ContextVar("sb3_equivariant_setting_up", default=None)
#: The wrappers ``observe_setup`` and ``observe_load`` installed (each class is wrapped once)
_OBSERVED: set[Any] = set()


def constructing_algorithm() -> BaseAlgorithm | None:
    """The algorithm whose ``_setup_model`` is running (building its policy and buffers), if any: see ``observe_setup``."""
    return _SETTING_UP.get()


@contextlib.contextmanager
def constructing(algorithm: BaseAlgorithm) -> Iterator[None]:
    """
    Within the block, ``constructing_algorithm()`` is ``algorithm``: for a component built for an algorithm outside its
    ``_setup_model`` (a rollout buffer the algorithm has no option for, installed afterwards).

    :param algorithm: The algorithm the components are built for
    """
    token = _SETTING_UP.set(algorithm)
    try:
        yield
    finally:
        _SETTING_UP.reset(token)


def observe_setup(algorithm_class: Any) -> None:
    """
    Make ``_setup_model`` of an algorithm class (and of its subclasses that call it) run with the algorithm as
    ``constructing_algorithm()``. Idempotent.

    :param algorithm_class: An SB3 algorithm class
    """
    setup = algorithm_class._setup_model
    if setup in _OBSERVED:
        return

    @functools.wraps(setup)
    def observed(self: BaseAlgorithm) -> None:
        with constructing(self):
            setup(self)

    _OBSERVED.add(observed)
    algorithm_class._setup_model = observed


def observe_load(algorithm_class: Any) -> None:
    """
    Make ``load`` of an algorithm class pass the policy's group of a file written before ``GROUP_RECORDS`` on as the
    ``GROUP_RECORDS`` keyword argument (see ``legacy_records``). Idempotent.

    :param algorithm_class: An SB3 algorithm class
    """
    load_function = algorithm_class.load.__func__
    if load_function in _OBSERVED:
        return

    @functools.wraps(load_function)
    def observed(cls: type[BaseAlgorithm], path: str | Path | io.BufferedIOBase, *args: Any, **kwargs: Any) -> Any:
        if GROUP_RECORDS not in kwargs:
            records = legacy_records(path)
            if records is not None:
                kwargs[GROUP_RECORDS] = records
        return load_function(cls, path, *args, **kwargs)

    _OBSERVED.add(observed)
    algorithm_class.load = classmethod(observed)


def legacy_records(path: str | Path | io.BufferedIOBase) -> dict[str, GroupRecord] | None:
    """
    For a model file of this package written before ``GROUP_RECORDS``: the policy's group, as its state dict keeps it
    (``LEGACY_RECORD_KEY``), in ``GROUP_RECORDS``'s form; ``None`` for any other file (and for one ``load`` cannot
    read either, so that ``load`` reports it).

    :param path: The model file, as ``load`` takes it
    """
    from stable_baselines3.common.save_util import open_path

    try:
        file = open_path(path, "r", verbose=0, suffix="zip")
    except (OSError, ValueError):
        return None
    start = file.tell()
    try:
        with zipfile.ZipFile(file) as archive:
            data = json.loads(archive.read("data"))
            module = data.get("policy_class", {}).get("__module__", "")
            if GROUP_RECORDS in data or not str(module).startswith("sb3_equivariant."):
                return None
            state = th.load(io.BytesIO(archive.read("policy.pth")), map_location="cpu", weights_only=True)
    except (OSError, KeyError, ValueError, AttributeError, zipfile.BadZipFile):
        return None
    finally:
        if isinstance(path, (str, Path)):
            file.close()
        else:
            file.seek(start)
    return None if LEGACY_RECORD_KEY not in state else {"policy_kwargs": _decode(state[LEGACY_RECORD_KEY])}


def vec_env_group_name(venv: VecEnv | None) -> str | None:
    """
    The registry name of a vectorised env's group: what its first env's wrapper declares as ``symmetry_group_name``
    (``GaitClock``), else its env id, with ``xN`` for each ``VecFrameStack(N)`` on it (see ``find_group``); ``None``
    when neither is known.

    :param venv: The vectorised env (or ``None``)
    """
    from stable_baselines3.common.vec_env import VecEnvWrapper, VecFrameStack

    if venv is None:
        return None
    stacks, inner = [], venv
    while isinstance(inner, VecEnvWrapper):
        if isinstance(inner, VecFrameStack):
            stacks.append(inner.stacked_obs.n_stack)
        inner = inner.venv
    if inner.has_attr("symmetry_group_name"):
        name = inner.get_attr("symmetry_group_name", indices=[0])[0]
    else:
        env_spec = inner.get_attr("spec", indices=[0])[0]
        name = None if env_spec is None else env_spec.id
    if name is None:
        return None
    return name + "".join(f"x{n}" for n in reversed(stacks))


def record_of(group: GroupLike, spec: Symmetry) -> GroupRecord:
    """What a file keeps of a component's group: the spec's record, under the name the group was found by."""
    name = group if isinstance(group, str) else group.get("name", spec.name) if isinstance(group, dict) else spec.name
    return {**spec.to_record(), "name": name}


def component_group(
    group: GroupLike | None,
    *,
    who: str,
    env: VecEnv | str | None = None,
    algorithm: BaseAlgorithm | None = None,
    kwargs_attribute: str | None = None,
    rotations: bool = True,
) -> tuple[GroupRecord, Symmetry]:
    """
    The group of an SB3 component, and the record a file keeps of it. In order: the group the algorithm's model file
    restored for the component (``GROUP_RECORDS[kwargs_attribute]``), so that a model stays exact to the group it
    was trained with wherever it is loaded, with or without an env; ``group`` (a registry name, a group or a
    record); the registered group of ``env``, found by ``vec_env_group_name``. The record is kept in the algorithm's
    ``GROUP_RECORDS`` for its model file.

    :param group: The group as given (``None``: the env's)
    :param who: The component, for messages
    :param env: The vectorised env (or its registry name) to fall back on (default: the algorithm's env)
    :param algorithm: The algorithm the component belongs to, if any (usually ``constructing_algorithm()``)
    :param kwargs_attribute: For a component the algorithm builds: the algorithm attribute holding the component's
        keyword arguments (``"policy_kwargs"``), under which its model file keeps the component's group
    :param rotations: Whether the component works with continuous rotation groups
    :return: The record (named as the group was found) and the group
    """
    records: dict[str, Any] = getattr(algorithm, GROUP_RECORDS, None) or {}
    restored = records.get(kwargs_attribute) if kwargs_attribute is not None else None
    if restored is not None:
        return restored, resolve_group(restored, who=who, rotations=rotations)
    if env is None and algorithm is not None:
        env = algorithm.env
    name = env if isinstance(env, str) or env is None else vec_env_group_name(env)
    fix = FIX if kwargs_attribute is None else f"Pass {kwargs_attribute}=dict(group=...) (a registry name or a GroupSpec)"
    spec = resolve_group(group, name, who=who, fix=fix, rotations=rotations)
    record = record_of(group if group is not None else name or spec.name, spec)
    if algorithm is not None and kwargs_attribute is not None:
        setattr(algorithm, GROUP_RECORDS, {**records, kwargs_attribute: record})
    return record, spec


def _decode(tensor: th.Tensor) -> GroupRecord:
    return json.loads(tensor.cpu().numpy().tobytes().decode())


def check_legacy_record(module: th.nn.Module, spec: Symmetry) -> None:
    """
    Let a policy load the state dicts of files written before ``GROUP_RECORDS``: their ``LEGACY_RECORD_KEY`` entry is
    taken out before loading, and a ``ValueError`` names the two groups if it records another group than ``spec``.

    :param module: The policy
    :param spec: Its group
    """

    def take_out(_: th.nn.Module, state_dict: dict, prefix: str, *args: Any) -> None:
        tensor = state_dict.pop(prefix + LEGACY_RECORD_KEY, None)
        if tensor is None:
            return
        recorded = resolve_group(_decode(tensor))
        if not recorded.same_matrices(spec):
            raise ValueError(
                f"these parameters were trained with the group '{recorded.name}', and this policy is equivariant to "
                f"'{spec.name}', another group: load them into a policy built with group={recorded.name!r}"
            )

    module.register_load_state_dict_pre_hook(take_out)

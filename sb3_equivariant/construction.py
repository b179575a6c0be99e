"""
What an SB3 component (a policy, a replay buffer) learns from the algorithm constructing it: SB3 builds them inside
``_setup_model`` without passing the algorithm, so this one place walks the call stack to find it (for its env), or
the model file ``BaseAlgorithm.load`` is reading (for the group it records). Nothing it finds is changed.
"""

from __future__ import annotations

import inspect
import json
from typing import Literal, overload

import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from sb3_equivariant.groups import GroupSpec, group_for
from sb3_equivariant.groups.registry import AnyGroup


def constructing_algorithm() -> BaseAlgorithm | None:
    """The SB3 algorithm whose ``_setup_model`` is building the caller, if any."""
    frame = inspect.currentframe()
    while frame is not None:
        owner = frame.f_locals.get("self")
        if isinstance(owner, BaseAlgorithm):
            return owner
        frame = frame.f_back
    return None


def vec_env_group_name(venv: VecEnv | None) -> str | None:
    """
    The registry name of a vectorised env's group, from its first env: what a wrapper declares as
    ``symmetry_group_name`` (``GaitClock``), else the env id; ``None`` when neither is known.

    :param venv: The vectorised env (or ``None``)
    """
    if venv is None:
        return None
    if venv.has_attr("symmetry_group_name"):
        return venv.get_attr("symmetry_group_name", indices=[0])[0]
    env_spec = venv.get_attr("spec", indices=[0])[0]
    return None if env_spec is None else env_spec.id


#: The policy buffer that keeps the record of its group (``GroupSpec.to_record`` as UTF-8 JSON bytes) in model files
GROUP_RECORD = "group_record"


def record_tensor(record: dict) -> th.Tensor:
    """A group record as a tensor a ``state_dict`` can hold: its JSON text's bytes."""
    return th.frombuffer(bytearray(json.dumps(record, sort_keys=True).encode()), dtype=th.uint8)


def keep_group_record(policy: th.nn.Module, group: str | AnyGroup | dict, spec: AnyGroup) -> None:
    """
    Give a policy the record of its group as a buffer, so that its algorithm's model file carries the group (see
    ``loading_record``) while the algorithm's ``policy_kwargs`` stay as the user gave them.

    :param policy: The policy
    :param group: The group as given (or its registry name)
    :param spec: The resolved spec
    """
    policy.register_buffer(GROUP_RECORD, record_tensor(record_of(group, spec)))


def loading_record() -> dict | None:
    """
    The group record in the policy parameters of the model file that ``BaseAlgorithm.load`` is loading, when that
    load is constructing the caller (the file's parameters are read before the policy is built from its settings).
    """
    load = BaseAlgorithm.load.__code__
    frame = inspect.currentframe()
    while frame is not None:
        if frame.f_code is load:
            params = frame.f_locals.get("params")
            state = params.get("policy") if isinstance(params, dict) else None
            if state is None or GROUP_RECORD not in state:
                return None
            return json.loads(state[GROUP_RECORD].cpu().numpy().tobytes().decode())
        frame = frame.f_back
    return None


@overload
def algorithm_group(
    group: str | AnyGroup | None, kwargs_attribute: str, who: str, rotations: Literal[False] = False
) -> tuple[str | AnyGroup | dict, GroupSpec]: ...


@overload
def algorithm_group(
    group: str | AnyGroup | None, kwargs_attribute: str, who: str, rotations: bool
) -> tuple[str | AnyGroup | dict, AnyGroup]: ...


def algorithm_group(
    group: str | AnyGroup | None, kwargs_attribute: str, who: str, rotations: bool = False
) -> tuple[str | AnyGroup | dict, AnyGroup]:
    """
    The group of a component an SB3 algorithm builds from ``<kwargs_attribute>`` (``policy_kwargs``,
    ``replay_buffer_kwargs``).

    A policy built by ``BaseAlgorithm.load`` gets the group recorded in the model file (``loading_record``): a model
    stays exact to the group it was trained with, wherever it is loaded, with or without an env. Otherwise ``group``
    is used, or without it the registered group of the env of the SB3 algorithm constructing the component (see
    ``vec_env_group_name``). The algorithm is only read, never changed.

    :param group: Registry name, ``GroupSpec`` or ``None``
    :param kwargs_attribute: The algorithm's attribute holding the component's keyword arguments
    :param who: Name of the component, for messages
    :param rotations: Whether the component works with continuous rotation groups (see ``group_for``)
    :return: The group as given (its registry name, or the file's record) and the resolved spec
    """
    recorded = loading_record() if kwargs_attribute == "policy_kwargs" else None
    if recorded is not None:
        return recorded, group_for(recorded, None, who, rotations=rotations)
    algorithm = constructing_algorithm()
    env_id = vec_env_group_name(algorithm.env) if algorithm is not None and group is None else None
    fix = f"Pass {kwargs_attribute}=dict(group=...) (a registry name or a GroupSpec)"
    spec = group_for(group, env_id, who, fix, rotations=rotations)
    if group is not None:
        return group, spec
    assert env_id is not None  # group_for finds no group without a group or an env id
    return env_id, spec


def record_of(group: str | AnyGroup | dict, spec: AnyGroup) -> dict:
    """What a file keeps of a component's group: the spec's record, under the name the group was found by."""
    name = group if isinstance(group, str) else group.get("name", spec.name) if isinstance(group, dict) else spec.name
    return {**spec.to_record(), "name": name}

"""
What an SB3 component (a policy, a replay buffer) learns from the algorithm constructing it: SB3 builds them inside
``_setup_model`` without passing the algorithm, so this one place walks the call stack to find it, for its env id and
for where to record the component's group.
"""

from __future__ import annotations

import inspect

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from sb3_equivariant.groups import GroupSpec, group_for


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


def algorithm_group(group: str | GroupSpec | None, kwargs_attribute: str, who: str) -> tuple[str | GroupSpec, GroupSpec]:
    """
    The group of a component an SB3 algorithm builds from ``<kwargs_attribute>`` (``policy_kwargs``,
    ``replay_buffer_kwargs``).

    Without ``group``, the registered group of the env of the SB3 algorithm constructing the component is used (see
    ``vec_env_group_name``).
    The group's record (name and matrices, ``GroupSpec.to_record``) is written into the constructing algorithm's
    ``kwargs_attribute``, so that its model file rebuilds exactly this group wherever it is loaded.

    :param group: Registry name, ``GroupSpec`` or ``None``
    :param kwargs_attribute: The algorithm's attribute holding the component's keyword arguments
    :param who: Name of the component, for messages
    :return: The group as given (or its registry name) and the resolved spec
    """
    algorithm = constructing_algorithm()
    env_id = vec_env_group_name(algorithm.env) if algorithm is not None and group is None else None
    spec = group_for(group, env_id, who, f"Pass {kwargs_attribute}=dict(group=...) (a registry name or a GroupSpec)")
    group = env_id if group is None else group
    if algorithm is not None and isinstance(getattr(algorithm, kwargs_attribute, None), dict):
        setattr(algorithm, kwargs_attribute, {**getattr(algorithm, kwargs_attribute), "group": record_of(group, spec)})
    return group, spec


def record_of(group: str | GroupSpec | dict, spec: GroupSpec) -> dict:
    """What a file keeps of a component's group: the spec's record, under the name the group was found by."""
    name = group if isinstance(group, str) else group.get("name", spec.name) if isinstance(group, dict) else spec.name
    return {**spec.to_record(), "name": name}

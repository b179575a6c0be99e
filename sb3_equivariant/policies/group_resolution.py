"""How a policy finds its symmetry group: ``policy_kwargs["group"]`` or the env id of the algorithm building it."""

from __future__ import annotations

import inspect

from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_equivariant.groups import GroupSpec, list_groups, resolve_group


def _constructing_algorithm() -> BaseAlgorithm | None:
    """The SB3 algorithm whose ``_setup_model`` is building the calling policy, if any."""
    frame = inspect.currentframe()
    while frame is not None:
        owner = frame.f_locals.get("self")
        if isinstance(owner, BaseAlgorithm):
            return owner
        frame = frame.f_back
    return None


def _env_id(algorithm: BaseAlgorithm) -> str | None:
    if algorithm.env is None:
        return None
    env_spec = algorithm.env.get_attr("spec", indices=[0])[0]
    return None if env_spec is None else env_spec.id


def resolve_policy_group(
    group: str | GroupSpec | None, observation_space: spaces.Space, action_space: spaces.Space
) -> tuple[str | GroupSpec, GroupSpec]:
    """
    Find and check the group of a policy.

    Without ``group``, the registered group of the env id of the SB3 algorithm constructing the policy is used, and its
    name is written into that algorithm's ``policy_kwargs`` so that ``save``/``load`` rebuild the same policy.

    :param group: Registry name, ``GroupSpec`` or ``None``
    :param observation_space: The policy's observation space
    :param action_space: The policy's action space
    :return: The group as given (or its registry name) and the resolved spec, checked against the spaces
    """
    if group is None:
        algorithm = _constructing_algorithm()
        env_id = _env_id(algorithm) if algorithm is not None else None
        if env_id is None or env_id not in list_groups():
            found = f"the env '{env_id}' has no registered group" if env_id else "the env id is unknown"
            raise ValueError(
                f"EquivMlpPolicy needs a symmetry group, and {found}. Registered groups: {', '.join(list_groups())}. "
                "Pass one with policy_kwargs=dict(group='CartPole-v1') (a registry name) or "
                "policy_kwargs=dict(group=GroupSpec(...)); see sb3_equivariant.groups.register_group"
            )
        group = env_id
        algorithm.policy_kwargs = {**algorithm.policy_kwargs, "group": env_id}
    spec = resolve_group(group)
    spec.check_spaces(observation_space, action_space)
    return group, spec

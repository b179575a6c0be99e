"""What every equivariant SB3 component does first: find its group and refuse options that would break equivariance."""

from __future__ import annotations

import inspect

from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.torch_layers import FlattenExtractor

from sb3_equivariant.groups import GroupSpec, list_groups, resolve_group


def _constructing_algorithm() -> BaseAlgorithm | None:
    """The SB3 algorithm whose ``_setup_model`` is building the caller, if any."""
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


def algorithm_group(group: str | GroupSpec | None, kwargs_attribute: str, who: str) -> tuple[str | GroupSpec, GroupSpec]:
    """
    The group of a component an SB3 algorithm builds from ``<kwargs_attribute>`` (``policy_kwargs``,
    ``replay_buffer_kwargs``).

    Without ``group``, the registered group of the env id of the SB3 algorithm constructing the component is used, and
    its name is written into that algorithm's ``kwargs_attribute`` so that ``save``/``load`` rebuild the same one.

    :param group: Registry name, ``GroupSpec`` or ``None``
    :param kwargs_attribute: The algorithm's attribute holding the component's keyword arguments
    :param who: Name of the component, for messages
    :return: The group as given (or its registry name) and the resolved spec
    """
    if group is None:
        algorithm = _constructing_algorithm()
        env_id = _env_id(algorithm) if algorithm is not None else None
        if algorithm is None or env_id is None or env_id not in list_groups():
            found = f"the env '{env_id}' has no registered group" if env_id else "the env id is unknown"
            raise ValueError(
                f"{who} needs a symmetry group, and {found}. Registered groups: {', '.join(list_groups())}. "
                f"Pass one with {kwargs_attribute}=dict(group='CartPole-v1') (a registry name) or "
                f"{kwargs_attribute}=dict(group=GroupSpec(...)); see sb3_equivariant.groups.register_group"
            )
        group = env_id
        setattr(algorithm, kwargs_attribute, {**getattr(algorithm, kwargs_attribute), "group": env_id})
    return group, resolve_group(group)


def resolve_policy_group(
    group: str | GroupSpec | None, observation_space: spaces.Space, action_space: spaces.Space
) -> tuple[str | GroupSpec, GroupSpec]:
    """
    Find the group of a policy (see ``algorithm_group``) and check it against the policy's spaces.

    :param group: Registry name, ``GroupSpec`` or ``None``
    :param observation_space: The policy's observation space
    :param action_space: The policy's action space
    :return: The group as given (or its registry name) and the resolved spec
    """
    group, spec = algorithm_group(group, "policy_kwargs", "EquivMlpPolicy")
    spec.check_spaces(observation_space, action_space)
    return group, spec


def reject_unsupported(use_sde: bool, features_extractor_class: type) -> None:
    """
    Refuse policy options under which equivariance cannot hold.

    :param use_sde: gSDE's state-dependent noise matrix is not equivariant
    :param features_extractor_class: only ``FlattenExtractor`` (the identity on flat ``Box`` observations) commutes
        with the group
    """
    if use_sde:
        raise ValueError(
            "EquivMlpPolicy does not support use_sde=True: gSDE's state-dependent noise matrix breaks equivariance; "
            "use the default Gaussian exploration"
        )
    if features_extractor_class is not FlattenExtractor:
        raise ValueError(
            f"EquivMlpPolicy needs features_extractor_class=FlattenExtractor, got {features_extractor_class.__name__}: "
            "another extractor would not be equivariant"
        )

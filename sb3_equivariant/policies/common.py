"""What every equivariant SB3 component does first: find its group and refuse options that would break equivariance."""

from __future__ import annotations

import warnings

import gymnasium as gym
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper, VecNormalize

from sb3_equivariant.construction import algorithm_group, constructing_algorithm
from sb3_equivariant.groups import GroupSpec
from sb3_equivariant.groups.spec import check_flat_box


def symmetry_breaking_wrappers(algorithm: BaseAlgorithm) -> list[str]:
    """
    What in an algorithm's env stack changes the observations before the policy sees them in a way that may not
    commute with the group: a plain ``VecNormalize`` that normalises observations, and gymnasium observation wrappers
    (seen through ``DummyVecEnv``).

    :param algorithm: The SB3 algorithm
    """
    from sb3_equivariant.vec_normalize import SymmetricVecNormalize

    found, env = [], algorithm.env
    while isinstance(env, VecEnvWrapper):
        if isinstance(env, VecNormalize) and env.norm_obs and not isinstance(env, SymmetricVecNormalize):
            found.append("VecNormalize (its running mean of a symmetric task is not symmetric: use SymmetricVecNormalize)")
        env = env.venv
    wrapper = env.envs[0] if isinstance(env, DummyVecEnv) and env.envs else None
    while isinstance(wrapper, gym.Wrapper):
        if isinstance(wrapper, (gym.ObservationWrapper, gym.wrappers.TransformObservation)):
            found.append(f"{type(wrapper).__name__} (an observation wrapper: equivariant only if it commutes with the group)")
        wrapper = wrapper.env
    return found


def warn_symmetry_breaking_wrappers(algorithm: BaseAlgorithm | None) -> None:
    """Warn if an algorithm's env stack may break the equivariance of its policy (see above)."""
    if algorithm is None or algorithm.env is None:
        return
    found = symmetry_breaking_wrappers(algorithm)
    if found:
        warnings.warn(
            "EquivMlpPolicy is exactly equivariant to the observations it receives, and these pass through "
            f"{'; '.join(found)}. The policy may then not be equivariant to the env's observations. The metrics "
            "measure in the env's observation space behind a VecNormalize, so its effect shows there; they cannot see "
            "behind a gymnasium wrapper",
            stacklevel=2,
        )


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
    check_flat_box(observation_space, "EquivMlpPolicy")  # the actual space named, before any group lookup
    group, spec = algorithm_group(group, "policy_kwargs", "EquivMlpPolicy")
    spec.check_spaces(observation_space, action_space)
    warn_symmetry_breaking_wrappers(constructing_algorithm())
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

"""What every equivariant SB3 component does first: find its group and refuse options that would break equivariance."""

from __future__ import annotations

import warnings

import gymnasium as gym
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper, VecNormalize

from sb3_equivariant.construction import algorithm_group, constructing_algorithm
from sb3_equivariant.groups import GroupSpec, RotationSpec
from sb3_equivariant.groups.registry import AnyGroup
from sb3_equivariant.groups.spec import check_flat_box
from sb3_equivariant.nn import CanonicalFrame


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
    group: str | AnyGroup | None,
    observation_space: spaces.Space,
    action_space: spaces.Space,
    rotations: bool = True,
    who: str = "EquivMlpPolicy",
) -> tuple[str | AnyGroup | dict, AnyGroup]:
    """
    Find the group of a policy (see ``algorithm_group``) and check it against the policy's spaces. A rotation group
    whose frame is a vector (undefined at the origin) is accepted with a warning that says so.

    :param group: Registry name, ``GroupSpec``, ``RotationSpec`` or ``None``
    :param observation_space: The policy's observation space
    :param action_space: The policy's action space
    :param rotations: Whether the policy takes continuous rotation groups
    :param who: The policy's name, for messages
    :return: The group as given (its registry name, or the record of the model file loaded) and the resolved spec
    """
    check_flat_box(observation_space, "EquivMlpPolicy")  # the actual space named, before any group lookup
    found, spec = algorithm_group(group, "policy_kwargs", who, rotations=rotations)
    spec.check_spaces(observation_space, action_space)
    if isinstance(spec, RotationSpec) and spec.frame_can_vanish:
        warnings.warn(
            f"group '{spec.name}': the frame pair {spec.frame} is a vector, which is zero at the origin. There the "
            "frame is undefined: the policy sees only the invariant entries (every rotating pair in the frame is "
            "zeroed) and its rotating actions are zero, which keeps it exactly equivariant but blind to the other "
            "rotating pairs at that point; near it, a small move of the frame pair turns the frame by a large angle",
            stacklevel=2,
        )
    warn_symmetry_breaking_wrappers(constructing_algorithm())
    return found, spec


def network_group(spec: AnyGroup) -> GroupSpec:
    """The finite group a policy's networks are equivariant to: a rotation group's on canonical observations."""
    return spec.inner if isinstance(spec, RotationSpec) else spec


def canonical_frame(spec: AnyGroup, with_actions: bool = False) -> CanonicalFrame | None:
    """
    The canonical frame of a rotation group's observations, or with ``with_actions`` of a critic's input (the
    observation followed by the action); ``None`` for a finite group.
    """
    if not isinstance(spec, RotationSpec):
        return None
    if not with_actions:
        return CanonicalFrame(spec.frame, spec.obs_pairs, spec.obs_dim)
    turned = [*spec.obs_pairs, *((x + spec.obs_dim, y + spec.obs_dim) for x, y in spec.action_pairs)]
    return CanonicalFrame(spec.frame, turned, spec.obs_dim + spec.action_dim)


def action_pairs(spec: AnyGroup) -> list[tuple[int, int]]:
    """The action pairs a rotation group turns (none for a finite group)."""
    return list(spec.action_pairs) if isinstance(spec, RotationSpec) else []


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

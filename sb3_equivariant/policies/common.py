"""What every equivariant SB3 component does first: find its group and refuse options that would break equivariance."""

from __future__ import annotations

import warnings
from typing import Any, Literal

import gymnasium as gym
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper, VecNormalize

from sb3_equivariant.construction import check_legacy_record, component_group, constructing_algorithm
from sb3_equivariant.groups import GroupLike, GroupRecord, GroupSpec, Representation, RotationSpec, Symmetry
from sb3_equivariant.groups.check import mask_failures, observation_mask
from sb3_equivariant.groups.image import ImageGroupSpec
from sb3_equivariant.groups.spec import check_flat_box
from sb3_equivariant.nn import CanonicalFrame
from sb3_equivariant.policies.bases import PolicyBase
from sb3_equivariant.policies.cnn_features import EquivCnnExtractor
from sb3_equivariant.policies.dict_features import KeyConcatExtractor

#: What observations a policy takes: a flat ``Box``, a ``Dict`` of them, or an image
ObservationKind = Literal["flat", "dict", "image"]


def symmetry_breaking_wrappers(algorithm: BaseAlgorithm, spec: Symmetry | None = None) -> list[str]:
    """
    What in an algorithm's env stack changes the observations before the policy sees them in a way that may not
    commute with the group: a plain ``VecNormalize`` that normalises observations, and gymnasium observation wrappers
    (seen through ``DummyVecEnv``) other than a mask that commutes with the group (rl_zoo3's ``NoVel`` envs).

    :param algorithm: The SB3 algorithm
    :param spec: The group (``None``: every observation wrapper is reported)
    """
    from sb3_equivariant.vec_normalize import SymmetricVecNormalize

    found, env = [], algorithm.env
    while isinstance(env, VecEnvWrapper):
        if isinstance(env, VecNormalize) and env.norm_obs and not isinstance(env, SymmetricVecNormalize):
            found.append("VecNormalize (its running mean of a symmetric task is not symmetric: use SymmetricVecNormalize)")
        env = env.venv
    wrapper = env.envs[0] if isinstance(env, DummyVecEnv) and env.envs else None
    while isinstance(wrapper, gym.Wrapper):
        mask = observation_mask(wrapper)
        # zeroing coordinates the group keeps apart from the others commutes with it
        commuting_mask = spec is not None and mask is not None and not mask_failures(spec, mask)
        # MiniGrid's ImgObsWrapper passes the image on alone, which is what an image group acts on
        image_only = isinstance(spec, ImageGroupSpec) and type(wrapper).__name__ == "ImgObsWrapper"
        if isinstance(wrapper, (gym.ObservationWrapper, gym.wrappers.TransformObservation)) and not (
            commuting_mask or image_only
        ):
            found.append(f"{type(wrapper).__name__} (an observation wrapper: equivariant only if it commutes with the group)")
        wrapper = wrapper.env
    return found


def warn_symmetry_breaking_wrappers(algorithm: BaseAlgorithm | None, spec: Symmetry | None = None) -> None:
    """Warn if an algorithm's env stack may break the equivariance of its policy (see above)."""
    if algorithm is None or algorithm.env is None:
        return
    found = symmetry_breaking_wrappers(algorithm, spec)
    if found:
        warnings.warn(
            "EquivMlpPolicy is exactly equivariant to the observations it receives, and these pass through "
            f"{'; '.join(found)}. The policy may then not be equivariant to the env's observations. The metrics "
            "measure in the env's observation space behind a VecNormalize, so its effect shows there; they cannot see "
            "behind a gymnasium wrapper",
            stacklevel=2,
        )


def policy_group(
    group: GroupLike | None,
    observation_space: spaces.Space,
    action_space: spaces.Space,
    *,
    who: str = "EquivMlpPolicy",
    rotations: bool = True,
    exact: bool = True,
    kind: ObservationKind = "flat",
) -> tuple[GroupRecord, Symmetry]:
    """
    Find the group of a policy (see ``component_group``) and check it against the policy's spaces. An exact policy
    warns of what in its env's stack may break its equivariance, and of a rotation group whose frame is a vector
    (undefined at the origin).

    :param group: Registry name, group, record or ``None`` (the env's)
    :param observation_space: The policy's observation space
    :param action_space: The policy's action space
    :param who: The policy's name, for messages
    :param rotations: Whether the policy takes continuous rotation groups
    :param exact: Whether the policy is exactly equivariant (the warnings are about that)
    :param kind: What observations the policy takes: ``"flat"`` (a flat ``Box``), ``"dict"`` (``Dict``,
        ``EquivMultiInputPolicy``) or ``"image"`` (``EquivCnnPolicy``)
    :return: The record its files keep and the group
    """
    check_observation_kind(observation_space, who, kind)  # the actual space named, before any group lookup
    algorithm = constructing_algorithm()
    record, spec = component_group(group, who=who, algorithm=algorithm, kwargs_attribute="policy_kwargs", rotations=rotations)
    spec.check_spaces(observation_space, action_space)
    if exact and isinstance(spec, RotationSpec) and spec.frame_can_vanish:
        warnings.warn(
            f"group '{spec.name}': the frame pair {spec.frame} is a vector, which is zero at the origin. There the "
            "frame is undefined: the policy sees only the invariant entries (every rotating pair in the frame is "
            "zeroed) and its rotating actions are zero, which keeps it exactly equivariant but blind to the other "
            "rotating pairs at that point; near it, a small move of the frame pair turns the frame by a large angle",
            stacklevel=2,
        )
    if exact:
        warn_symmetry_breaking_wrappers(algorithm, spec)
    return record, spec


#: What each kind of observation space is, and the policy that takes it
TAKES: dict[ObservationKind, tuple[str, str]] = {
    "dict": ("Dict observations", "EquivMultiInputPolicy (PPO, A2C, TD3, DDPG, SAC, TQC, DQN)"),
    "image": ("images (H, W, C) or (C, H, W)", "EquivCnnPolicy"),
    "flat": ("flat Box observations", "EquivMlpPolicy"),
}


def space_kind(observation_space: spaces.Space) -> ObservationKind:
    """The kind of an observation space: ``"dict"``, ``"image"`` (a 3-d ``Box``) or ``"flat"``."""
    if isinstance(observation_space, spaces.Dict):
        return "dict"
    return "image" if isinstance(observation_space, spaces.Box) and len(observation_space.shape) == 3 else "flat"


def check_observation_kind(observation_space: spaces.Space, who: str, kind: ObservationKind) -> None:
    """
    ``ValueError`` naming the policy to use unless a policy gets the kind of observation space it takes (see
    ``space_kind``); a flat one must also be a flat ``Box`` (``check_flat_box``).
    """
    found = space_kind(observation_space)
    if found != kind:
        space = str(observation_space)
        if isinstance(observation_space, spaces.Dict):
            space = f"a Dict (keys {', '.join(observation_space.spaces)})"
        raise ValueError(f"{who} takes {TAKES[kind][0]}, but the observation space is {space}: use {TAKES[found][1]}")
    if kind == "flat":
        check_flat_box(observation_space, who)


def group_features(
    spec: Symmetry, features_extractor_class: type, features_extractor_kwargs: dict[str, Any] | None
) -> tuple[type, dict[str, Any] | None]:
    """
    The features extractor of an equivariant policy and its arguments: as given for flat observations (where
    ``reject_unsupported`` admits ``FlattenExtractor`` only), ``KeyConcatExtractor`` in the group's key order for
    ``Dict`` ones.
    """
    if isinstance(spec, ImageGroupSpec):
        return features_extractor_class, {**(features_extractor_kwargs or {}), "group": spec.to_record()}
    if spec.keys is None:
        return features_extractor_class, features_extractor_kwargs
    return KeyConcatExtractor, {"keys": spec.keys.names}


def feature_inputs(group: GroupSpec, features_dim: int) -> tuple[Representation, int]:
    """
    How the networks behind a features extractor see its features: copies of the network group's observation
    representation (one for flat and ``Dict`` observations; for images, ``features_dim / |G|`` regular channels).
    """
    return group.obs, features_dim // group.obs_dim


class GroupPolicy(PolicyBase):
    """
    What every policy with a group does with it: keeps its record in the policy's own files
    (``_get_constructor_parameters``) and takes the state dicts of earlier files (``check_legacy_record``).
    """

    group_record: GroupRecord
    group_spec: Symmetry
    #: What observations the policy takes (see ``check_observation_kind``)
    observation_kind: ObservationKind = "flat"
    #: The features extractor the policy takes by default
    default_extractor: type = FlattenExtractor

    def _keep_group(self, record: GroupRecord, spec: Symmetry) -> None:
        """Keep the group (call once the module is initialised)."""
        self.group_record, self.group_spec = record, spec
        check_legacy_record(self, spec)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "group": self.group_record}


def canonical_frame(spec: Symmetry) -> CanonicalFrame | None:
    """The canonical frame of a rotation group's observations; ``None`` for a finite group."""
    if spec.frame is None:
        return None
    return CanonicalFrame(spec.frame, spec.obs_pairs, spec.obs_dim)


def reject_unsupported(use_sde: bool, features_extractor_class: type, kind: ObservationKind = "flat") -> None:
    """
    Refuse policy options under which equivariance cannot hold.

    :param use_sde: gSDE's state-dependent noise matrix is not equivariant
    :param features_extractor_class: only ``FlattenExtractor`` (the identity on flat ``Box`` observations) commutes
        with the group; on ``Dict`` observations, ``KeyConcatExtractor`` (which ``group_features`` puts in its place);
        on images, ``EquivCnnExtractor`` (built with the policy's group)
    :param kind: What observations the policy takes
    """
    if use_sde:
        raise ValueError(
            "EquivMlpPolicy does not support use_sde=True: gSDE's state-dependent noise matrix breaks equivariance; "
            "use the default Gaussian exploration"
        )
    if kind == "image" and features_extractor_class is not EquivCnnExtractor:
        raise ValueError(
            f"EquivCnnPolicy needs features_extractor_class=EquivCnnExtractor, got {features_extractor_class.__name__}: "
            "another extractor would not be equivariant (set its layers with features_extractor_kwargs=dict(layers=...))"
        )
    if kind != "image" and features_extractor_class not in (FlattenExtractor, KeyConcatExtractor):
        raise ValueError(
            f"EquivMlpPolicy needs features_extractor_class=FlattenExtractor, got {features_extractor_class.__name__}: "
            "another extractor would not be equivariant"
        )

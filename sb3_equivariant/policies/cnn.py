"""
``"EquivCnnPolicy"``: the equivariant policies of image observations, SB3's ``CnnPolicy`` counterparts. An
``EquivCnnExtractor`` built with the policy's image group (``ImageGroupSpec``) turns the image into channels of the
group's regular representation, and the equivariant networks and heads of the flat policies take those features: the
logits or Q-values permuted with the actions, the action mean moved by the action matrices, values invariant.
"""

from __future__ import annotations

from typing import Any

from gymnasium import spaces
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from sb3_equivariant.policies.actor_critic import EquivActorCriticPolicy
from sb3_equivariant.policies.cnn_features import EquivCnnExtractor
from sb3_equivariant.policies.off_policy import EquivSACPolicy, EquivTD3Policy
from sb3_equivariant.policies.q_learning import EquivDQNPolicy


class EquivActorCriticCnnPolicy(EquivActorCriticPolicy):
    """
    Actor-critic policy for PPO and A2C on images, exactly equivariant to an image group of the env (see
    ``EquivActorCriticPolicy``). Takes ``CnnPolicy``'s arguments: the layers of ``EquivCnnExtractor`` through
    ``features_extractor_kwargs`` (``features_dim``, ``layers``), ``normalize_images``, ``share_features_extractor``;
    as ``CnnPolicy`` with its ``NatureCNN``, no hidden layers after the extractor by default (``net_arch=[]``).

    :param group: Registry name, ``ImageGroupSpec`` or its record; default: the group registered for the env id
    """

    observation_kind = "image"
    alias = "EquivCnnPolicy"
    rotations = False

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.Tanh,
        features_extractor_class: type = EquivCnnExtractor,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=[] if net_arch is None else net_arch,
            activation_fn=activation_fn,
            features_extractor_class=features_extractor_class,
            **kwargs,
        )


class EquivCnnDQNPolicy(EquivDQNPolicy):
    """
    DQN policy on images whose Q-network and target are equivariant to an image group: ``Q(g s) = P_g Q(s)``. Takes
    ``CnnPolicy``'s arguments (see ``EquivActorCriticCnnPolicy``); no hidden layers after the extractor by default, as
    DQN's ``CnnPolicy``.
    """

    observation_kind = "image"
    alias = "EquivCnnPolicy"
    default_extractor = EquivCnnExtractor


class EquivCnnTD3Policy(EquivTD3Policy):
    """
    TD3/DDPG policy on images with an equivariant actor and invariant critics behind ``EquivCnnExtractor`` (see
    ``EquivTD3Policy``); takes ``CnnPolicy``'s arguments. Rotation groups are refused (a canonical frame of an image is
    not defined).
    """

    observation_kind = "image"
    alias = "EquivCnnPolicy"
    default_extractor = EquivCnnExtractor
    rotations = False


class EquivCnnSACPolicy(EquivSACPolicy):
    """SAC policy on images (see ``EquivCnnTD3Policy`` and ``EquivSACPolicy``)."""

    observation_kind = "image"
    alias = "EquivCnnPolicy"
    default_extractor = EquivCnnExtractor
    rotations = False

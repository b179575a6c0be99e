"""
``"EquivCnnPolicy"``: the equivariant policies of image observations, SB3's ``CnnPolicy`` counterparts. An
``EquivCnnExtractor`` built with the policy's image group (``ImageGroupSpec``) turns the image into channels of the
group's regular representation, and the equivariant networks and heads of the flat policies take those features: the
logits or Q-values permuted with the actions, the action mean moved by the action matrices, values invariant.
"""

from __future__ import annotations

from sb3_equivariant.policies.actor_critic import EquivActorCriticPolicy
from sb3_equivariant.policies.cnn_features import EquivCnnExtractor
from sb3_equivariant.policies.off_policy import EquivSACPolicy, EquivTD3Policy
from sb3_equivariant.policies.q_learning import EquivDQNPolicy


class EquivActorCriticCnnPolicy(EquivActorCriticPolicy):
    """
    Actor-critic policy for PPO and A2C on images, exactly equivariant to an image group of the env (see
    ``EquivActorCriticPolicy``). Takes ``CnnPolicy``'s arguments: the layers of ``EquivCnnExtractor`` through
    ``features_extractor_kwargs`` (``features_dim``, ``layers``), ``normalize_images``, ``share_features_extractor``.
    The hidden layers after the extractor are SB3's for any extractor but ``NatureCNN``: 64 x 64 for the actor and
    the critic (``net_arch=[]`` for none), so ``CnnPolicy`` with the plain ``EquivCnnExtractor`` is the same network.

    :param group: Registry name, ``ImageGroupSpec`` or its record; default: the group registered for the env id
    """

    observation_kind = "image"
    alias = "EquivCnnPolicy"
    default_extractor = EquivCnnExtractor
    rotations = False


class EquivCnnDQNPolicy(EquivDQNPolicy):
    """
    DQN policy on images whose Q-network and target are equivariant to an image group: ``Q(g s) = P_g Q(s)``. Takes
    ``CnnPolicy``'s arguments (see ``EquivActorCriticCnnPolicy``); 64 x 64 hidden layers after the extractor by default,
    as DQN's ``CnnPolicy`` with any extractor but ``NatureCNN``.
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

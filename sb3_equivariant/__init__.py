"""Exactly equivariant policies for Stable-Baselines3: ``PPO("EquivMlpPolicy", "CartPole-v1")``."""

from sb3_equivariant.groups import GroupSpec, get_group, list_groups, register_group
from sb3_equivariant.policies import EquivActorCriticPolicy

__version__ = "0.1.0"

__all__ = ["EquivActorCriticPolicy", "GroupSpec", "__version__", "get_group", "list_groups", "register_group"]

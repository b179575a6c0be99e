"""Exactly equivariant policies for Stable-Baselines3: ``PPO("EquivMlpPolicy", "CartPole-v1")``."""

from sb3_equivariant import envs, goal_env, registration
from sb3_equivariant.extras import name_env_extras
from sb3_equivariant.groups import (
    GroupSpec,
    ImageGroupSpec,
    RotationSpec,
    find_group,
    get_group,
    list_groups,
    register_group,
)

__version__ = "0.1.0"


def __getattr__(name: str):
    if name == "EquivActorCriticPolicy":  # torch and SB3 are imported only when a policy is asked for
        from sb3_equivariant.policies import EquivActorCriticPolicy

        return EquivActorCriticPolicy
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


registration.install()
envs.register()  # MirrorMaze-v0, a maze with action masks, and its group
goal_env.register()  # PointGoal-v0, a goal-conditioned point mass with Dict observations, and its group
name_env_extras()  # LunarLander without Box2D names the package's extra

__all__ = [
    "EquivActorCriticPolicy",
    "GroupSpec",
    "ImageGroupSpec",
    "RotationSpec",
    "__version__",
    "find_group",
    "get_group",
    "list_groups",
    "register_group",
]

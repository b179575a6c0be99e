"""SB3 policies built from equivariant networks; importing this registers ``"EquivMlpPolicy"``."""

from stable_baselines3 import A2C, PPO

from sb3_equivariant.policies.actor_critic import EquivActorCriticPolicy, EquivMlpExtractor

for _algo in (PPO, A2C):
    _algo.policy_aliases["EquivMlpPolicy"] = EquivActorCriticPolicy

__all__ = ["EquivActorCriticPolicy", "EquivMlpExtractor"]

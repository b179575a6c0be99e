"""SB3 policies built from equivariant networks; importing this registers ``"EquivMlpPolicy"`` for every algorithm."""

from sb3_contrib import TQC
from stable_baselines3 import A2C, PPO, SAC, TD3

from sb3_equivariant.policies.actor_critic import EquivActorCriticPolicy, EquivMlpExtractor
from sb3_equivariant.policies.off_policy import EquivSACPolicy, EquivTD3Policy, EquivTQCPolicy

# DDPG inherits TD3's alias dict
for _algo, _policy in ((PPO, EquivActorCriticPolicy), (A2C, EquivActorCriticPolicy), (TD3, EquivTD3Policy)):
    _algo.policy_aliases["EquivMlpPolicy"] = _policy
SAC.policy_aliases["EquivMlpPolicy"] = EquivSACPolicy
TQC.policy_aliases["EquivMlpPolicy"] = EquivTQCPolicy

__all__ = ["EquivActorCriticPolicy", "EquivMlpExtractor", "EquivSACPolicy", "EquivTD3Policy", "EquivTQCPolicy"]

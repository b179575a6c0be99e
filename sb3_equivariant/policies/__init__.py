"""
SB3 policies built from equivariant networks. Importing this registers ``"EquivMlpPolicy"`` for PPO, A2C, TD3, DDPG
and SAC (importing ``sb3_equivariant.policies.tqc`` does it for sb3-contrib's TQC), and ``"RelaxedEquivMlpPolicy"``
(the same with a residual pathway prior on the actor) for PPO, A2C, TD3, DDPG and SAC. It also registers the
mirror-loss baseline ``"MirrorLossMlpPolicy"`` (plain networks, soft symmetry loss) for PPO, A2C and SAC; not for TD3
and DDPG, whose actor is called several times per gradient step.
"""

from stable_baselines3 import A2C, PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy

from sb3_equivariant.construction import observe_load, observe_setup
from sb3_equivariant.policies.actor_critic import EquivActorCriticPolicy, EquivMlpExtractor
from sb3_equivariant.policies.mirror_loss import MirrorLossActorCriticPolicy, MirrorLossSACPolicy
from sb3_equivariant.policies.off_policy import EquivSACPolicy, EquivTD3Policy
from sb3_equivariant.policies.relaxed import RelaxedEquivActorCriticPolicy, RelaxedEquivSACPolicy, RelaxedEquivTD3Policy

_algo: type[BaseAlgorithm]
_policy: type[BasePolicy]
# DDPG inherits TD3's alias dict
for _algo, _policy in ((PPO, EquivActorCriticPolicy), (A2C, EquivActorCriticPolicy), (TD3, EquivTD3Policy)):
    _algo.policy_aliases["EquivMlpPolicy"] = _policy
SAC.policy_aliases["EquivMlpPolicy"] = EquivSACPolicy
for _algo, _policy in (
    (PPO, RelaxedEquivActorCriticPolicy),
    (A2C, RelaxedEquivActorCriticPolicy),
    (TD3, RelaxedEquivTD3Policy),
    (SAC, RelaxedEquivSACPolicy),
):
    _algo.policy_aliases["RelaxedEquivMlpPolicy"] = _policy
for _algo, _policy in ((PPO, MirrorLossActorCriticPolicy), (A2C, MirrorLossActorCriticPolicy), (SAC, MirrorLossSACPolicy)):
    _algo.policy_aliases["MirrorLossMlpPolicy"] = _policy
# Every SB3 algorithm builds its policy and buffers in these classes' _setup_model (its own calls them first)
observe_setup(OnPolicyAlgorithm)
observe_setup(OffPolicyAlgorithm)
observe_load(BaseAlgorithm)


def __getattr__(name: str):
    if name == "EquivTQCPolicy":  # sb3-contrib is imported only when TQC's policy is asked for
        from sb3_equivariant.policies.tqc import EquivTQCPolicy

        return EquivTQCPolicy
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "EquivActorCriticPolicy",
    "EquivMlpExtractor",
    "EquivSACPolicy",
    "EquivTD3Policy",
    "EquivTQCPolicy",
    "MirrorLossActorCriticPolicy",
    "MirrorLossSACPolicy",
    "RelaxedEquivActorCriticPolicy",
    "RelaxedEquivSACPolicy",
    "RelaxedEquivTD3Policy",
]

"""
SB3 policies built from equivariant networks: ``"EquivMlpPolicy"`` for PPO, A2C, TD3, DDPG, SAC, DQN
(``sb3_equivariant.policies.q_learning``) and sb3-contrib's TQC (``sb3_equivariant.policies.tqc``), CrossQ
(``sb3_equivariant.policies.crossq``), QR-DQN (``sb3_equivariant.policies.qrdqn``), TRPO (the actor-critic policy),
MaskablePPO (``sb3_equivariant.policies.maskable``) and ARS (``sb3_equivariant.policies.ars``, with
``"EquivLinearPolicy"``), ``"EquivMlpLstmPolicy"`` for sb3-contrib's RecurrentPPO
(``sb3_equivariant.policies.recurrent``), ``"EquivMultiInputPolicy"`` for ``Dict`` observations (goals, HER) for
PPO, A2C, TD3, DDPG, SAC, TQC and DQN, ``"RelaxedEquivMlpPolicy"`` (the same with a residual pathway prior on the
actor) for PPO, A2C, TRPO, TD3, DDPG and SAC, and the mirror-loss baseline ``"MirrorLossMlpPolicy"`` (plain networks,
soft symmetry loss) for PPO, A2C and SAC (RecurrentPPO's ``"MirrorLossMlpLstmPolicy"``, through time, in
``sb3_equivariant.policies.recurrent_mirror_loss``); not for TD3 and DDPG, whose actor is called several times per
gradient step. Which name is which class for which algorithm is the algorithm's entry in ``sb3_equivariant.algorithms``,
and importing the package adds those names to the algorithms' ``policy_aliases`` (``sb3_equivariant.registration``).
"""

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

from sb3_equivariant.algorithms import register_policies
from sb3_equivariant.construction import observe_load, observe_setup
from sb3_equivariant.policies.actor_critic import EquivActorCriticPolicy, EquivMlpExtractor, EquivMultiInputActorCriticPolicy
from sb3_equivariant.policies.dict_features import KeyConcatExtractor
from sb3_equivariant.policies.mirror_loss import MirrorLossActorCriticPolicy, MirrorLossSACPolicy
from sb3_equivariant.policies.off_policy import (
    EquivMultiInputSACPolicy,
    EquivMultiInputTD3Policy,
    EquivSACPolicy,
    EquivTD3Policy,
)
from sb3_equivariant.policies.q_learning import EquivDQNPolicy, EquivMultiInputDQNPolicy
from sb3_equivariant.policies.relaxed import RelaxedEquivActorCriticPolicy, RelaxedEquivSACPolicy, RelaxedEquivTD3Policy

register_policies("stable_baselines3")  # when this package's import is what imported SB3, the names are added here
# Every SB3 algorithm builds its policy and buffers in these classes' _setup_model (its own calls them first)
observe_setup(OnPolicyAlgorithm)
observe_setup(OffPolicyAlgorithm)
observe_load(BaseAlgorithm)


def __getattr__(name: str):
    if name in ("EquivTQCPolicy", "EquivMultiInputTQCPolicy"):  # sb3-contrib is imported only when asked for
        from sb3_equivariant.policies import tqc

        return getattr(tqc, name)
    if name == "EquivCrossQPolicy":
        from sb3_equivariant.policies.crossq import EquivCrossQPolicy

        return EquivCrossQPolicy
    if name == "EquivQRDQNPolicy":
        from sb3_equivariant.policies.qrdqn import EquivQRDQNPolicy

        return EquivQRDQNPolicy
    if name in ("EquivARSPolicy", "EquivARSLinearPolicy"):
        from sb3_equivariant.policies import ars

        return getattr(ars, name)
    if name == "EquivRecurrentActorCriticPolicy":
        from sb3_equivariant.policies.recurrent import EquivRecurrentActorCriticPolicy

        return EquivRecurrentActorCriticPolicy
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "EquivARSLinearPolicy",
    "EquivARSPolicy",
    "EquivActorCriticPolicy",
    "EquivCrossQPolicy",
    "EquivDQNPolicy",
    "EquivMlpExtractor",
    "EquivMultiInputActorCriticPolicy",
    "EquivMultiInputDQNPolicy",
    "EquivMultiInputSACPolicy",
    "EquivMultiInputTD3Policy",
    "EquivMultiInputTQCPolicy",
    "EquivQRDQNPolicy",
    "EquivRecurrentActorCriticPolicy",
    "EquivSACPolicy",
    "EquivTD3Policy",
    "EquivTQCPolicy",
    "KeyConcatExtractor",
    "MirrorLossActorCriticPolicy",
    "MirrorLossSACPolicy",
    "RelaxedEquivActorCriticPolicy",
    "RelaxedEquivSACPolicy",
    "RelaxedEquivTD3Policy",
]

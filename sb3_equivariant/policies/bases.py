"""
The SB3 and sb3-contrib classes the policy mixins (``_GroupActor``, ``_EquivCritic``, ``_EquivOffPolicy``,
``_Relaxed``, ``_MirrorLoss``, ...) are mixed into, as the type checker sees the mixins' bases: what a mixin reads of
them and calls through ``super()``. At run time every one is ``object``, so that each concrete class resolves its
methods exactly through the bases it lists.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from typing import Any

    from gymnasium import spaces
    from stable_baselines3.common.policies import BaseModel, BasePolicy
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, MlpExtractor
    from stable_baselines3.common.type_aliases import Schedule
    from stable_baselines3.sac.policies import Actor
    from torch import nn

    #: Any SB3 policy or actor
    PolicyBase = BasePolicy
    #: SAC's squashed Gaussian actor (TQC's is a copy of it)
    SquashedGaussianActorBase = Actor

    class ActorBase(BasePolicy):
        """The actors of TD3, SAC and TQC."""

        net_arch: list[int]
        features_dim: int
        activation_fn: type[nn.Module]

    class ActorCriticBase(BasePolicy):
        """SB3's ``ActorCriticPolicy`` and sb3-contrib's ``MaskableActorCriticPolicy``."""

        net_arch: list[int] | dict[str, list[int]]
        activation_fn: type[nn.Module]
        ortho_init: bool
        features_dim: int
        features_extractor: BaseFeaturesExtractor
        pi_features_extractor: BaseFeaturesExtractor
        vf_features_extractor: BaseFeaturesExtractor
        log_std_init: float
        action_dist: Any  # SB3's Distribution, sb3-contrib's MaskableDistribution
        mlp_extractor: MlpExtractor
        action_net: nn.Module
        value_net: nn.Linear
        log_std: nn.Parameter

    class CriticBase(BaseModel):
        """SB3's ``ContinuousCritic`` and TQC's ``Critic``."""

        features_extractor: BaseFeaturesExtractor
        share_features_extractor: bool
        n_critics: int
        q_networks: list[nn.Module]

        def __init__(self, *args: Any, net_arch: list[int], activation_fn: type[nn.Module], **kwargs: Any) -> None: ...

    class ScheduledPolicyBase(BasePolicy):
        """A policy built with a learning-rate schedule: ``ActorCriticPolicy``, ``SACPolicy``, ..."""

        def __init__(
            self, observation_space: spaces.Space, action_space: spaces.Space, lr_schedule: Schedule, *args: Any, **kwargs: Any
        ) -> None: ...

    class OffPolicyBase(BasePolicy):
        """``TD3Policy``, ``SACPolicy`` and TQC's ``TQCPolicy``."""

        actor_kwargs: dict[str, Any]
        critic_kwargs: dict[str, Any]

        def __init__(
            self, observation_space: spaces.Space, action_space: spaces.Space, lr_schedule: Schedule, *args: Any, **kwargs: Any
        ) -> None: ...

        def _build(self, lr_schedule: Schedule) -> None: ...

else:
    PolicyBase = SquashedGaussianActorBase = ActorBase = ActorCriticBase = CriticBase = ScheduledPolicyBase = OffPolicyBase = (
        object
    )

"""
``"EquivMlpLstmPolicy"`` for sb3-contrib's RecurrentPPO: the actor's and the critic's LSTMs are ``EquivariantLSTM``
(hidden and cell states in the regular representation), followed by the equivariant networks and heads of
``EquivMlpPolicy``. From the zero state (and after every episode start, which zeroes it), a mirrored observation
sequence gives the mirrored states, the mirrored action distributions and the same values at every step. Importing it
needs sb3-contrib.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from sb3_equivariant.algorithms import register_policies
from sb3_equivariant.construction import observe_setup
from sb3_equivariant.nn import EquivariantLinear, EquivariantLSTM, hidden_channels
from sb3_equivariant.policies.actor_critic import EquivActorCriticPolicy, EquivMlpExtractor

# RecurrentPPO builds its policy in a _setup_model of its own, which does not call OnPolicyAlgorithm's
observe_setup(RecurrentPPO)


class EquivRecurrentActorCriticPolicy(EquivActorCriticPolicy, RecurrentActorCriticPolicy):
    """
    RecurrentPPO's ``MlpLstmPolicy``, exactly equivariant: equivariant LSTMs for the actor and (``enable_critic_lstm``)
    the critic, or the actor's shared (``shared_lstm``), or an equivariant linear map into the regular representation
    for a critic without one; then ``EquivMlpPolicy``'s networks and heads (``log_std`` shared by the action
    dimensions the group permutes). ``lstm_hidden_size`` counts hidden units, a multiple of the group order; the
    states keep the shape ``lstm_hidden_state_shape`` gives. Takes ``MlpLstmPolicy``'s arguments plus ``group``, and
    no ``lstm_kwargs`` (the LSTM has PyTorch's defaults: biases, no dropout); finite groups only (a rotation group's
    canonical frame, chosen anew at every step, would not carry the states from one step to the next).

    :param group: Registry name or ``GroupSpec``; default: the group registered for the algorithm's env id
    """

    rotations = False
    alias = "EquivMlpLstmPolicy"

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        *args: Any,
        lstm_kwargs: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        if lstm_kwargs:
            raise ValueError(
                f"EquivMlpLstmPolicy takes no lstm_kwargs (got {sorted(lstm_kwargs)}): its LSTM has PyTorch's defaults "
                "(biases, no dropout, sequence first); remove lstm_kwargs"
            )
        super().__init__(observation_space, action_space, lr_schedule, *args, **kwargs)
        # RecurrentActorCriticPolicy built torch LSTMs (and a linear critic); the equivariant ones replace them
        obs, layers = self.network_group.obs, self.lstm_actor.num_layers
        # sb3-contrib types the LSTMs as nn.LSTM; it calls them as one and reads num_layers, hidden_size, input_size
        self.lstm_actor = EquivariantLSTM(obs, self.lstm_output_dim, layers)  # type: ignore[assignment]
        if self.lstm_critic is not None:
            self.lstm_critic = EquivariantLSTM(obs, self.lstm_output_dim, layers)  # type: ignore[assignment]
        if self.critic is not None:
            channels = hidden_channels(self.lstm_output_dim, obs.order)
            self.critic = EquivariantLinear(obs, obs.regular(), 1, channels)  # type: ignore[assignment]
        self.to(self.device)
        optimizer_class: Callable[..., th.optim.Optimizer] = self.optimizer_class  # see EquivActorCriticPolicy._build
        self.optimizer = optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), **lstm_options(self)}

    @staticmethod
    def _process_sequence(
        features: th.Tensor, lstm_states: tuple[th.Tensor, th.Tensor], episode_starts: th.Tensor, lstm: nn.LSTM
    ) -> tuple[th.Tensor, th.Tensor]:
        """sb3-contrib's pass through a batch of sequences, with the LSTM's weights assembled once for all its steps."""
        process = RecurrentActorCriticPolicy._process_sequence
        if not isinstance(lstm, EquivariantLSTM):
            return process(features, lstm_states, episode_starts, lstm)
        with lstm.assembled():
            return process(features, lstm_states, episode_starts, lstm)

    def _build_mlp_extractor(self) -> None:
        group = self.network_group
        try:
            channels = hidden_channels(self.lstm_output_dim, group.order)
        except ValueError as error:
            raise ValueError(f"lstm_hidden_size={self.lstm_output_dim}: {error}") from None
        self.mlp_extractor = EquivMlpExtractor(
            group,
            self.net_arch,
            self.activation_fn,
            hidden_gain=np.sqrt(2) if self.ortho_init else None,
            inputs=(group.obs.regular(), channels),
        )


def lstm_options(policy: RecurrentActorCriticPolicy) -> dict[str, Any]:
    """
    A recurrent policy's LSTM options, which sb3-contrib's policies leave out of their constructor parameters (a
    policy rebuilt from those, or a policy file, would have other sizes).

    :param policy: A recurrent policy of sb3-contrib's (``MlpLstmPolicy``, ``EquivMlpLstmPolicy``)
    """
    return {
        "lstm_hidden_size": policy.lstm_output_dim,
        "n_lstm_layers": policy.lstm_actor.num_layers,
        "shared_lstm": policy.shared_lstm,
        "enable_critic_lstm": policy.enable_critic_lstm,
        "lstm_kwargs": policy.lstm_kwargs or None,
    }


register_policies("sb3_contrib")  # when this module's import is what imported sb3-contrib, the names are added here

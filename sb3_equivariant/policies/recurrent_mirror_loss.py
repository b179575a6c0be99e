"""
``"MirrorLossMlpLstmPolicy"``: sb3-contrib's RecurrentPPO ``MlpLstmPolicy`` trained with the mirror loss through time,
the soft-constraint baseline of ``mirror_loss`` for a policy with memory. A plain LSTM's state has no mirror image, so
the loss is taken where it is well defined: at the steps of a training sequence from an episode start on, where the
state of the mirrored sequence is the zero state too. There it compares the actor's outputs over the mirrored
observations with the mirrored outputs, ``(mu(F_g s_1..t) - G_g mu(s_1..t))^2``. Importing it needs sb3-contrib.
"""

from __future__ import annotations

from typing import Any

import torch as th
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from stable_baselines3.common.policies import BasePolicy

from sb3_equivariant.algorithms import register_policies
from sb3_equivariant.groups import GroupSpec
from sb3_equivariant.nn.mirror import mirror_loss, with_loss_gradient
from sb3_equivariant.policies.mirror_loss import _MirrorLossPolicy
from sb3_equivariant.policies.recurrent import lstm_options


def recurrent_mirror_loss(
    policy: RecurrentActorCriticPolicy,
    obs: th.Tensor,
    states: tuple[th.Tensor, ...],
    episode_starts: th.Tensor,
    group: GroupSpec,
) -> th.Tensor | None:
    """
    The (unweighted) mirror loss of a recurrent policy's actor on a batch of sequences, as RecurrentPPO trains on them
    (sequence-major, each from its stored state): the mean over the non-identity elements, the steps from an episode
    start on and the output entries (the action mean, or the logits) of ``(mu(F_g s) - G_g mu(s))^2``, every image run
    through the actor's LSTM as a sequence of its own; ``None`` when no step follows an episode start.

    :param policy: The recurrent policy
    :param obs: Observations, shape (n_sequences * length, obs_dim)
    :param states: The actor LSTM's states at the sequences' starts, each (layers, n_sequences, hidden)
    :param episode_starts: Whether each step starts an episode, shape (n_sequences * length,)
    :param group: The symmetry group
    """
    n_sequences, order = states[0].shape[1], group.order
    starts = episode_starts.reshape(n_sequences, -1)
    defined = (starts.cummax(dim=1).values > 0).reshape(-1)
    if not bool(defined.any()):
        return None
    obs_matrices = th.tensor(group.obs.matrices[1:], dtype=obs.dtype, device=obs.device)
    images = th.einsum("gij,bj->gbi", obs_matrices, obs.reshape(-1, group.obs_dim))
    every = th.cat([obs.reshape(1, -1, group.obs_dim), images]).reshape(-1, group.obs_dim)  # the images' own sequences
    every_states = (
        states[0].repeat(1, order, 1),
        states[1].repeat(1, order, 1),
    )  # unmirrored: the steps counted follow a reset
    features = BasePolicy.extract_features(policy, every, policy.pi_features_extractor)
    latent, _ = policy._process_sequence(features, every_states, starts.repeat(order, 1).reshape(-1), policy.lstm_actor)
    outputs = policy.action_net(policy.mlp_extractor.forward_actor(latent)).reshape(order, len(defined), -1)[:, defined]
    action_matrices = th.tensor(group.action.matrices[1:], dtype=outputs.dtype, device=outputs.device)
    return mirror_loss(outputs[0], outputs[1:], action_matrices)


class MirrorLossRecurrentActorCriticPolicy(_MirrorLossPolicy, RecurrentActorCriticPolicy):
    """
    RecurrentPPO's ``MlpLstmPolicy`` (same networks, same arguments) trained with the mirror loss through time (see the
    module): ``evaluate_actions``, which ``RecurrentPPO.train`` calls once per gradient step, adds the gradient of
    ``w * recurrent_mirror_loss`` to the returned log-probabilities, before gradient clipping. Padding steps of a
    sequence after an episode start count too: their zero observations are their own mirror images.

    :param mirror_loss_weight: ``w`` (default 4, as Yu, Turk & Liu); 0 turns the loss off
    :param group: Registry name or ``GroupSpec``; default: the group registered for the algorithm's env id
    """

    last_mirror_loss: float = float("nan")  # before the first gradient step with a step after an episode start

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), **lstm_options(self)}

    def evaluate_actions(  # type: ignore[override]  # sb3-contrib's signature, with the states and episode starts
        self, obs: th.Tensor, actions: th.Tensor, lstm_states: RNNStates, episode_starts: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """
        sb3-contrib's ``evaluate_actions``, with the log-probabilities carrying the mirror loss's gradient.

        :return: Values, log-probabilities (same values) and entropy
        """
        values, log_prob, entropy = super().evaluate_actions(obs, actions, lstm_states, episode_starts)
        if self.mirror_loss_weight == 0 or self.group_spec.order == 1 or not th.is_grad_enabled():
            return values, log_prob, entropy
        loss = recurrent_mirror_loss(self, obs, lstm_states.pi, episode_starts, self.group_spec)
        if loss is None:
            return values, log_prob, entropy
        self.last_mirror_loss = loss.item()
        return values, with_loss_gradient(log_prob, self.mirror_loss_weight * loss), entropy


register_policies("sb3_contrib")  # when this module's import is what imported sb3-contrib, the names are added here

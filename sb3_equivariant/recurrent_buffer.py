"""
``SymmetricRecurrentRolloutBuffer``: the augmentation baseline for sb3-contrib's RecurrentPPO, whose minibatches are
sequences and whose LSTMs start each one from a stored state. Importing it needs sb3-contrib.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib.common.recurrent.buffers import RecurrentRolloutBuffer
from sb3_contrib.common.recurrent.type_aliases import RecurrentRolloutBufferSamples, RNNStates
from stable_baselines3.common.vec_env import VecNormalize

from sb3_equivariant.buffers import _BufferGroup
from sb3_equivariant.groups import GroupLike

#: The stored LSTM states, as RecurrentRolloutBuffer names them: actor and critic, hidden and cell
STATES = ("hidden_states_pi", "cell_states_pi", "hidden_states_vf", "cell_states_vf")


class SymmetricRecurrentRolloutBuffer(_BufferGroup, RecurrentRolloutBuffer):
    """
    RecurrentPPO's rollout buffer whose every minibatch of sequences comes with its images under every non-identity
    group element: each env's rollout mirrored whole (observations by ``F_g``, actions by ``G_g``). The LSTM states
    an image sequence starts from are not the stored ones mirrored (a plain LSTM's states have no mirror image): they
    are recomputed by running the rollout's policy over the mirrored observations of each env, from the state its
    mirrored trajectory had at the end of the previous rollout (zero at first; every episode start zeroes it), once
    per rollout when its returns are computed. Advantages, returns, old values and old log-probabilities are repeated
    unchanged, as ``SymmetricRolloutBuffer`` does. RecurrentPPO has no option for its buffer class: ``sb3-equivariant
    train`` and ``compare`` install it (``rollout_buffer_class`` in the YAML entry, the ``augmented`` arm), and
    in code ``install_rollout_buffer`` does.

    :param buffer_size: Steps per env in a rollout
    :param observation_space: Observation space (a flat ``Box``)
    :param action_space: Action space
    :param hidden_state_shape: ``(n_steps, n_layers, n_envs, hidden_size)``
    :param device: PyTorch device
    :param gae_lambda: Factor for trade-off of bias vs variance for Generalized Advantage Estimator
    :param gamma: Discount factor
    :param n_envs: Number of parallel environments
    :param group: Registry name or ``GroupSpec``; default: the group registered for the algorithm's env id
    """

    _kwargs_attribute = "rollout_buffer_kwargs"

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        hidden_state_shape: tuple[int, int, int, int],
        device: th.device | str = "auto",
        gae_lambda: float = 1,
        gamma: float = 0.99,
        n_envs: int = 1,
        group: GroupLike | None = None,
    ) -> None:
        if not isinstance(observation_space, spaces.Box):
            raise ValueError(f"SymmetricRecurrentRolloutBuffer takes flat Box observations, not {observation_space}")
        self._find_group(group, observation_space, action_space)
        self._carried: list[RNNStates] | None = None  # each element's mirrored trajectory's states, across rollouts
        self._image_states: list[dict[str, np.ndarray]] = []
        self._images: list[dict[str, np.ndarray]] | None = None  # the images in get()'s layout, made when first sampled
        super().__init__(buffer_size, observation_space, action_space, hidden_state_shape, device, gae_lambda, gamma, n_envs)

    def reset(self) -> None:
        super().reset()
        self._image_states, self._images = [], None

    def compute_returns_and_advantage(self, last_values: th.Tensor, dones: np.ndarray) -> None:
        super().compute_returns_and_advantage(last_values, dones)
        algorithm = None if self._algorithm is None else self._algorithm()
        if algorithm is None:
            raise RuntimeError("SymmetricRecurrentRolloutBuffer recomputes its images' states with its algorithm's policy")
        self._image_states = [self._replay(algorithm.policy, g) for g in range(1, self.group_spec.order)]

    def _replay(self, policy: Any, g: int) -> dict[str, np.ndarray]:
        """The LSTM states before every step of element g's image of the rollout (``STATES``, stored layout)."""
        spec, n_layers, hidden = self.group_spec, self.hidden_state_shape[1], self.hidden_state_shape[3]
        if self._carried is None:
            zeros = th.zeros((n_layers, self.n_envs, hidden), device=self.device)
            self._carried = [RNNStates((zeros, zeros), (zeros, zeros)) for _ in range(1, spec.order)]
        states = self._carried[g - 1]
        out = {name: np.zeros(self.hidden_state_shape, dtype=np.float32) for name in STATES}
        with th.no_grad():
            for t in range(self.buffer_size):
                for name, state in zip(STATES, (*states.pi, *states.vf)):
                    out[name][t] = state.cpu().numpy()
                obs = self.to_torch(spec.transform_obs(g, self.observations[t]).astype(np.float32))
                states = _step(policy, obs, states, self.to_torch(self.episode_starts[t]))
        self._carried[g - 1] = states
        return out

    def _get_samples(  # type: ignore[override]  # sb3-contrib's signature, which adds env_change
        self, batch_inds: np.ndarray, env_change: np.ndarray, env: VecNormalize | None = None
    ) -> RecurrentRolloutBufferSamples:
        samples = [super()._get_samples(batch_inds, env_change, env)]
        stored = {name: self.__dict__[name] for name in ("observations", "actions", *STATES)}
        try:
            for image in self._flat_images():
                self.__dict__.update(image)  # the same sequences, read from the image's arrays
                samples.append(super()._get_samples(batch_inds, env_change, env))
        finally:
            self.__dict__.update(stored)
        return _joined(samples)

    def _flat_images(self) -> list[dict[str, np.ndarray]]:
        """Each image's observations, actions and LSTM states, in the layout ``get`` gave the stored ones."""
        if self._images is None:
            if len(self._image_states) != self.group_spec.order - 1:
                raise RuntimeError("SymmetricRecurrentRolloutBuffer: compute the returns before sampling the rollout")
            spec = self.group_spec
            self._images = [
                {
                    "observations": spec.transform_obs(g, self.observations).astype(np.float32),
                    "actions": spec.transform_action(g, self.actions).astype(np.float32),
                    **{name: self.swap_and_flatten(array.swapaxes(1, 2)) for name, array in states.items()},
                }
                for g, states in enumerate(self._image_states, start=1)
            ]
        return self._images


def _step(policy: Any, obs: th.Tensor, states: RNNStates, starts: th.Tensor) -> RNNStates:
    """The actor's and the critic's LSTM states after one step of every env, as the policy's forward pass has them."""
    features = policy.extract_features(obs)
    pi_features, vf_features = (features, features) if policy.share_features_extractor else features
    _, pi = policy._process_sequence(pi_features, states.pi, starts, policy.lstm_actor)
    if policy.lstm_critic is not None:
        _, vf = policy._process_sequence(vf_features, states.vf, starts, policy.lstm_critic)
    else:  # a shared LSTM (its states, as the critic reads them) or a critic without one (the actor's, as SB3 keeps them)
        vf = pi
    return RNNStates(pi, vf)


def _joined(samples: list[RecurrentRolloutBufferSamples]) -> RecurrentRolloutBufferSamples:
    """Minibatches of sequences side by side: the sequences of each after those of the one before."""

    def states(which: str) -> tuple[th.Tensor, th.Tensor]:
        return tuple(th.cat([getattr(s.lstm_states, which)[i] for s in samples], dim=1) for i in range(2))  # type: ignore[return-value]

    fields = {
        name: th.cat([getattr(s, name) for s in samples])
        for name in RecurrentRolloutBufferSamples._fields
        if name != "lstm_states"
    }
    return RecurrentRolloutBufferSamples(**fields, lstm_states=RNNStates(states("pi"), states("vf")))


def install_rollout_buffer(model: Any, buffer_class: type = SymmetricRecurrentRolloutBuffer, **kwargs: Any) -> None:
    """
    Replace a RecurrentPPO model's rollout buffer (which its constructor has no option for) with another of the same
    sizes, built for the model as its own would be. A model loaded from a file has its own buffer again.

    :param model: A RecurrentPPO model
    :param buffer_class: The buffer class (a ``RecurrentRolloutBuffer``)
    :param kwargs: Further arguments of the buffer (``group``)
    """
    from sb3_equivariant.construction import constructing

    old = model.rollout_buffer
    with constructing(model):
        model.rollout_buffer = buffer_class(
            old.buffer_size,
            model.observation_space,
            model.action_space,
            old.hidden_state_shape,
            model.device,
            gae_lambda=model.gae_lambda,
            gamma=model.gamma,
            n_envs=model.n_envs,
            **kwargs,
        )

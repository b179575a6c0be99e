"""
The data-augmentation baselines: ``SymmetricReplayBuffer`` (off-policy) stores every transition with all its group
images, ``SymmetricHerReplayBuffer`` every episode with all its images (HER's), ``SymmetricRolloutBuffer`` (PPO, A2C)
extends every minibatch with them.
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import ReplayBuffer, RolloutBuffer
from stable_baselines3.common.type_aliases import RolloutBufferSamples
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_equivariant.construction import GROUP_RECORDS, component_group, constructing_algorithm
from sb3_equivariant.groups import GroupLike, GroupSpec, ImageGroupSpec


class _BufferGroup:
    """
    The group of a buffer: the one its model file restored, the one given, or the env's (see ``component_group``). A
    buffer built without any (a model of an earlier version loaded without an env, whose training gets one with
    ``set_env``) finds the env's group when it is first used, from the algorithm using it.
    """

    _kwargs_attribute: str
    _group_spec: GroupSpec | ImageGroupSpec | None
    #: The algorithm that built the buffer, whose env gives the group of a buffer built without one
    _algorithm: weakref.ReferenceType[BaseAlgorithm] | None
    #: The group as given, or the name it was found by
    group: GroupLike | None

    def _find_group(self, group: GroupLike | None, observation_space: spaces.Space, action_space: spaces.Space) -> None:
        self._group_given, self._spaces = group, (observation_space, action_space)
        self.group, self._group_spec = None, None
        algorithm = constructing_algorithm()
        self._algorithm = None if algorithm is None else weakref.ref(algorithm)
        restored = self._kwargs_attribute in (getattr(algorithm, GROUP_RECORDS, None) or {})
        if group is None and algorithm is not None and algorithm.env is None and not restored:
            return
        _ = self.group_spec

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_algorithm": None}  # a saved buffer does not carry its algorithm

    @property
    def group_spec(self) -> GroupSpec | ImageGroupSpec:
        """The buffer's group."""
        if self._group_spec is None:
            who = type(self).__name__
            algorithm = None if self._algorithm is None else self._algorithm()
            record, spec = component_group(
                self._group_given, who=who, algorithm=algorithm, kwargs_attribute=self._kwargs_attribute, rotations=False
            )
            assert isinstance(spec, (GroupSpec, ImageGroupSpec))  # rotations=False refuses the others
            spec.check_spaces(*self._spaces)
            self.group = self._group_given if self._group_given is not None else record["name"]
            self._group_spec = spec
        return self._group_spec


class SymmetricReplayBuffer(_BufferGroup, ReplayBuffer):
    """
    Replay buffer that stores, for every transition (s, a, r, s', done), its images (F_g s, G_g a, r, F_g s', done)
    under every group element: symmetry by data augmentation, the baseline that exact equivariance is compared with.
    Use it through ``replay_buffer_class=SymmetricReplayBuffer`` with any off-policy algorithm and policy. The buffer
    fills ``|G|`` times faster: ``buffer_size`` counts stored transitions, images included.

    :param buffer_size: Max number of element in the buffer
    :param observation_space: Observation space
    :param action_space: Action space
    :param device: PyTorch device
    :param n_envs: Number of parallel environments
    :param optimize_memory_usage: Not supported (next observations would be overwritten by the images)
    :param handle_timeout_termination: As in ``ReplayBuffer``
    :param group: Registry name or ``GroupSpec``; default: the group registered for the algorithm's env id
    """

    _kwargs_attribute = "replay_buffer_kwargs"

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        group: GroupLike | None = None,
    ) -> None:
        if optimize_memory_usage:
            raise ValueError(
                "SymmetricReplayBuffer does not support optimize_memory_usage=True: that mode stores next observations "
                "in the next slot, which the group images overwrite"
            )
        self._find_group(group, observation_space, action_space)
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=False,
            handle_timeout_termination=handle_timeout_termination,
        )

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        spec = self.group_spec
        for g in range(spec.order):
            action_g = spec.transform_action(g, np.asarray(action))
            super().add(spec.transform_obs(g, obs), spec.transform_obs(g, next_obs), action_g, reward, done, infos)


class SymmetricHerReplayBuffer(_BufferGroup, HerReplayBuffer):
    """
    SB3's ``HerReplayBuffer`` that stores every episode with its images under every group element (Kaleidoscope
    Experience Replay, Lin et al. 2020): the symmetric HER baseline. Each image is an episode of its own, kept as the
    episode of one more env (``|G| n_envs`` in all, the originals first), so that HER relabels an image with the
    achieved goals of the same image: the mirror of relabelling the original, because ``achieved_goal`` and
    ``desired_goal`` share one representation. Rewards are invariant, and HER recomputes them with the env's
    ``compute_reward``. Use it through ``replay_buffer_class=SymmetricHerReplayBuffer`` with any off-policy algorithm
    and policy; ``buffer_size`` counts stored transitions, images included.

    :param group: Registry name or ``GroupSpec`` of ``Dict`` observations; default: the group registered for the
        algorithm's env id
    :param kwargs: ``HerReplayBuffer``'s arguments (``n_sampled_goal``, ``goal_selection_strategy``, ...)
    """

    _kwargs_attribute = "replay_buffer_kwargs"

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        env: VecEnv,
        device: th.device | str = "auto",
        n_envs: int = 1,
        group: GroupLike | None = None,
        **kwargs: Any,
    ) -> None:
        self._find_group(group, observation_space, action_space)
        order = self.group_spec.order
        super().__init__(buffer_size, observation_space, action_space, env, device=device, n_envs=n_envs * order, **kwargs)

    def add(  # type: ignore[override]
        self,
        obs: dict[str, np.ndarray],
        next_obs: dict[str, np.ndarray],
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        spec = self.group_spec
        assert isinstance(spec, GroupSpec)  # its check_spaces took the Dict space
        elements = range(spec.order)

        def images(value: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
            moved = [spec.transform_obs(g, value) for g in elements]
            return {key: np.concatenate([m[key] for m in moved]) for key in value}

        actions = np.concatenate([spec.transform_action(g, np.asarray(action)) for g in elements])
        rewards, dones = (np.tile(np.asarray(x), (spec.order,) + (1,) * (np.ndim(x) - 1)) for x in (reward, done))
        super().add(images(obs), images(next_obs), actions, rewards, dones, list(infos) * spec.order)


class SymmetricRolloutBuffer(_BufferGroup, RolloutBuffer):
    """
    Rollout buffer whose every minibatch comes with its images under every non-identity group element: mirror data
    augmentation for PPO and A2C, as in rsl_rl's symmetry extension (Mittal et al., ICRA 2024). Observations are
    transformed by ``F_g`` and actions by ``G_g`` (``Discrete`` actions permuted); advantages, returns, old values and
    old log-probabilities are repeated unchanged. The old log-probability of an image is thus taken equal to the
    original's, as rsl_rl does: exact when the rollout policy is equivariant, an approximation otherwise. A minibatch
    of ``batch_size`` samples becomes ``batch_size * |G|`` samples (original first, then one block per element, in
    group order); the number of minibatches per epoch is unchanged, and A2C's ``get(None)`` (the whole buffer) is
    augmented alike. Use it through ``rollout_buffer_class=SymmetricRolloutBuffer`` with any policy; the stored
    rollout itself is not augmented. Dict observations (``DictRolloutBuffer``) are not supported.

    :param buffer_size: Max number of element in the buffer
    :param observation_space: Observation space (a flat ``Box``)
    :param action_space: Action space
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
        device: th.device | str = "auto",
        gae_lambda: float = 1,
        gamma: float = 0.99,
        n_envs: int = 1,
        group: GroupLike | None = None,
    ) -> None:
        if isinstance(observation_space, spaces.Dict):
            raise ValueError(
                "SymmetricRolloutBuffer does not support Dict observation spaces (DictRolloutBuffer); the groups act on "
                "flat Box observations: flatten them first (e.g. gymnasium.wrappers.FlattenObservation)"
            )
        self._find_group(group, observation_space, action_space)
        super().__init__(
            buffer_size, observation_space, action_space, device=device, gae_lambda=gae_lambda, gamma=gamma, n_envs=n_envs
        )

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> RolloutBufferSamples:
        samples = super()._get_samples(batch_inds, env)
        return samples._replace(**self._augmented(samples, batch_inds))

    def _augmented(self, samples: Any, batch_inds: np.ndarray) -> dict[str, th.Tensor]:
        """
        The fields of a minibatch followed by their images under every non-identity element.

        :param samples: The minibatch as the buffer class it extends gives it
        :param batch_inds: Its indices in the flattened buffer
        """
        spec = self.group_spec
        obs, actions = self.observations[batch_inds], self.actions[batch_inds]
        images = [spec.transform_obs(g, obs) for g in range(1, spec.order)]
        image_actions = [spec.transform_action(g, actions).astype(np.float32, copy=False) for g in range(1, spec.order)]
        return {
            "observations": th.cat([samples.observations, *map(self.to_torch, images)]),
            "actions": th.cat([samples.actions, *map(self.to_torch, image_actions)]),
            "old_values": samples.old_values.repeat(spec.order),
            "old_log_prob": samples.old_log_prob.repeat(spec.order),
            "advantages": samples.advantages.repeat(spec.order),
            "returns": samples.returns.repeat(spec.order),
        }

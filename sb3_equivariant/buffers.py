"""``SymmetricReplayBuffer``: the data-augmentation baseline, every transition stored with all its group images."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer

from sb3_equivariant.construction import algorithm_group
from sb3_equivariant.groups import GroupSpec


class SymmetricReplayBuffer(ReplayBuffer):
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

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        group: str | GroupSpec | None = None,
    ) -> None:
        if optimize_memory_usage:
            raise ValueError(
                "SymmetricReplayBuffer does not support optimize_memory_usage=True: that mode stores next observations "
                "in the next slot, which the group images overwrite"
            )
        self.group, self.group_spec = algorithm_group(group, "replay_buffer_kwargs", "SymmetricReplayBuffer")
        self.group_spec.check_spaces(observation_space, action_space)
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

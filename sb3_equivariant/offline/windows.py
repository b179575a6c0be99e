"""Episodes to Decision Transformer context windows: returns-to-go, normalised states, scaled actions, left padding."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_equivariant.errors import UserError
from sb3_equivariant.groups import GroupSpec
from sb3_equivariant.vec_normalize import SymmetricRunningMeanStd


@dataclass
class Episode:
    """
    One recorded episode.

    :param states: (T, obs_dim) observations before each action
    :param actions: (T, action_dim) for ``Box``, (T,) indices for ``Discrete``
    :param rewards: (T,)
    """

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray

    def __len__(self) -> int:
        return len(self.rewards)


def returns_to_go(rewards: np.ndarray) -> np.ndarray:
    """Undiscounted return from each step to the end of the episode."""
    return np.cumsum(np.asarray(rewards, dtype=np.float64)[::-1])[::-1]


class ActionScaler:
    """
    ``Box`` actions to [-1, 1] and back (the model's tanh range); ``Discrete`` actions stay indices.

    A group that maps the ``Box`` onto itself (``GroupSpec.check_spaces``) commutes with this affine scaling.

    :param action_space: The environment's action space
    """

    def __init__(self, action_space: spaces.Space) -> None:
        if isinstance(action_space, spaces.Discrete):
            self.discrete = True
            self.low = self.high = np.zeros(0)  # indices are not scaled
        elif isinstance(action_space, spaces.Box) and len(action_space.shape) == 1:
            if not (np.isfinite(action_space.low).all() and np.isfinite(action_space.high).all()):
                raise UserError(f"the Decision Transformer needs bounded Box actions (tanh head), got {action_space}")
            self.discrete = False
            self.low, self.high = action_space.low.astype(np.float64), action_space.high.astype(np.float64)
        else:
            raise UserError(f"the Decision Transformer supports Discrete and flat Box actions, got {action_space}")

    def scale(self, actions: np.ndarray) -> np.ndarray:
        if self.discrete:
            return np.asarray(actions, dtype=np.int64)
        return (2.0 * (np.asarray(actions) - self.low) / (self.high - self.low) - 1.0).astype(np.float32)

    def unscale(self, actions: np.ndarray) -> np.ndarray:
        if self.discrete:
            return np.asarray(actions, dtype=np.int64)
        return (self.low + (np.clip(actions, -1.0, 1.0) + 1.0) * 0.5 * (self.high - self.low)).astype(np.float32)


class StateNormalizer:
    """
    ``(s - mean) / std``. ``fit`` takes the statistics of the states and all their images under the group (exactly
    symmetric, see ``SymmetricRunningMeanStd``), so normalising commutes with every ``F_g``; with the trivial group
    they are the plain dataset statistics.

    :param mean: Per-coordinate mean
    :param std: Per-coordinate standard deviation
    """

    def __init__(self, mean: np.ndarray, std: np.ndarray) -> None:
        self.mean, self.std = np.asarray(mean, dtype=np.float64), np.asarray(std, dtype=np.float64)

    @classmethod
    def fit(cls, group: GroupSpec, states: np.ndarray) -> StateNormalizer:
        """
        The symmetrised statistics of ``states``.

        :param group: The environment's group
        :param states: (N, obs_dim) all dataset states
        """
        rms = SymmetricRunningMeanStd(group.obs, epsilon=0.0)
        rms.update(np.asarray(states, dtype=np.float64))
        return cls(rms.mean, np.sqrt(rms.var) + 1e-6)

    def __call__(self, states: np.ndarray) -> np.ndarray:
        return ((np.asarray(states) - self.mean) / self.std).astype(np.float32)


def left_pad(steps: dict[str, np.ndarray], context: int, axis: int = 0) -> dict[str, np.ndarray]:
    """
    Left-pad the step arrays of a window (time along ``axis``) with zeros to ``context`` steps and add ``mask``
    (1 for real steps). Zeros are invariant under every group element, so padding commutes with the group.

    :param steps: ``states``, ``actions``, ``returns_to_go``, ``timesteps``, each with the same number of steps
    :param context: K
    :param axis: The time axis (1 for a batch of windows)
    """
    n = next(iter(steps.values())).shape[axis]
    out = {}
    for key, value in steps.items():
        shape = list(value.shape)
        shape[axis] = context - n
        out[key] = np.concatenate([np.zeros(shape, value.dtype), value], axis=axis)
    shape = list(out["timesteps"].shape)
    mask = np.zeros(shape, np.float32)
    mask[(slice(None),) * axis + (slice(context - n, None),)] = 1.0
    out["mask"] = mask
    return out


class TrajectoryWindows:
    """
    Samples training batches of K-step windows from episodes, the episode in proportion to its length and the
    window start uniformly within it; windows running past the episode's end are left-padded (zeros, mask 0).

    Each batch holds ``states`` (B, K, obs_dim) normalised, ``actions`` (B, K, action_dim) in [-1, 1] or (B, K)
    indices, ``returns_to_go`` (B, K, 1) divided by ``return_scale``, ``timesteps`` (B, K) and ``mask`` (B, K).

    :param episodes: The dataset's episodes
    :param group: The group (for the symmetrised state statistics)
    :param action_space: The environment's action space
    :param context: K
    :param return_scale: Returns-to-go are divided by this
    """

    def __init__(
        self,
        episodes: list[Episode],
        group: GroupSpec,
        action_space: spaces.Space,
        context: int = 20,
        return_scale: float = 1000.0,
    ) -> None:
        if not episodes or not any(len(e) for e in episodes):
            raise UserError("no non-empty episodes to train on")
        self.episodes = [e for e in episodes if len(e)]
        self.context, self.return_scale = context, return_scale
        self.normalizer = StateNormalizer.fit(group, np.concatenate([e.states for e in self.episodes]))
        self.scaler = ActionScaler(action_space)
        self.obs_dim = self.episodes[0].states.shape[1]
        self._states = [self.normalizer(e.states) for e in self.episodes]
        self._actions = [self.scaler.scale(e.actions) for e in self.episodes]
        self._rtg = [(returns_to_go(e.rewards) / return_scale).astype(np.float32) for e in self.episodes]
        lengths = np.array([len(e) for e in self.episodes], dtype=np.float64)
        self._p = lengths / lengths.sum()

    def window(self, episode: int, start: int) -> dict[str, np.ndarray]:
        """The window of episode ``episode`` starting at step ``start``, left-padded to K."""
        stop = min(start + self.context, len(self.episodes[episode]))
        steps = {
            "states": self._states[episode][start:stop],
            "actions": self._actions[episode][start:stop],
            "returns_to_go": self._rtg[episode][start:stop, None],
            "timesteps": np.arange(start, stop),
        }
        return left_pad(steps, self.context)

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, th.Tensor]:
        """
        A random batch.

        :param batch_size: Windows per batch
        :param rng: Random generator
        """
        episodes = rng.choice(len(self.episodes), size=batch_size, p=self._p)
        windows = [self.window(int(e), int(rng.integers(len(self.episodes[e])))) for e in episodes]
        return {key: th.as_tensor(np.stack([w[key] for w in windows])) for key in windows[0]}

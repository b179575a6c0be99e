"""``SymmetricVecNormalize``: ``VecNormalize`` whose statistics keep a policy behind it exactly equivariant."""

from __future__ import annotations

import copy

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from sb3_equivariant.construction import component_group
from sb3_equivariant.groups import GroupLike, GroupSpec, Representation
from sb3_equivariant.groups.representation import signed_permutations
from sb3_equivariant.groups.symmetrizer import invariant_basis


class NonFiniteObservation(ValueError):
    """A NaN or infinite observation (or reward), refused before it reaches the statistics or the policy."""


def _first_non_finite(arr: np.ndarray, what: str) -> str | None:
    """Where ``arr`` (env first) has its first NaN or infinite entry, in words; ``None`` if it has none."""
    bad = np.argwhere(~np.isfinite(arr))
    if not len(bad):
        return None
    where = f"env {bad[0][0]}" + (f", coordinate {bad[0][-1]}" if arr.ndim > 1 else "")
    return f"non-finite {what} ({where}: {arr[tuple(bad[0])]})"


def _check_terminal_observations(dones: np.ndarray, infos: list[dict]) -> None:
    """``NonFiniteObservation`` naming the first env whose terminal observation has a NaN or infinite entry."""
    for index, (done, info) in enumerate(zip(dones, infos)):
        terminal = info.get("terminal_observation") if done else None
        if terminal is None:
            continue
        parts = terminal.values() if isinstance(terminal, dict) else [terminal]
        terminal = np.concatenate([np.asarray(part, dtype=np.float64).reshape(-1) for part in parts])
        bad = np.flatnonzero(~np.isfinite(terminal))
        if len(bad):
            raise NonFiniteObservation(
                f"non-finite terminal observation (env {index}, coordinate {bad[0]}: {terminal[bad[0]]}): refused "
                "before it reaches the policy. Find what made the env return it"
            )


def _index_maps(matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """``signed_permutations`` of the matrices with float64 signs (what every update multiplies by), or ``None``."""
    signed = signed_permutations(matrices)
    return None if signed is None else (signed[0], signed[1].astype(np.float64))


class SymmetricRunningMeanStd(RunningMeanStd):
    """
    Running mean and variance of the observations *and all their images under the group*, kept exactly symmetric:
    the mean in the invariant subspace of ``F`` (``F_g mean = mean``) and the variance constant on each orbit of
    coordinates, so that ``(x - mean) / std`` commutes with every ``F_g``.

    :param rep: The group's observation representation
    :param epsilon: Initial count, as in ``RunningMeanStd``
    """

    def __init__(self, rep: Representation, epsilon: float = 1e-4) -> None:
        super().__init__(epsilon=epsilon, shape=(rep.dim,))
        self.obs_matrices = rep.matrices
        self._signed = _index_maps(rep.matrices)
        basis = invariant_basis(rep)
        self._mean_projector = basis.T @ basis
        self._orbits = rep.orbits()

    def symmetrize(self, mean: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        Project moments onto their symmetric form: mean onto the invariant subspace, variance averaged per orbit.

        :param mean: Per-coordinate mean
        :param var: Per-coordinate variance
        """
        orbit_var = np.bincount(self._orbits, weights=var) / np.bincount(self._orbits)
        return self._mean_projector @ mean, orbit_var[self._orbits]

    def update(self, arr: np.ndarray) -> None:
        bad = _first_non_finite(arr, "observation")
        if bad:
            raise NonFiniteObservation(
                f"{bad}: the symmetric statistics mix each coordinate with its images, so it would spoil all of them; "
                "they are left unchanged. Find what made the env return it"
            )
        # the statistics of the augmented batch (every image F_g x) are the symmetric ones; signed permutations are
        # applied by indexing: the images the product with the float64 matrices gives, without the product, and in
        # its row-major layout (the mean and variance sum in the order the layout gives)
        arr = np.asarray(arr, dtype=np.float64)
        if self._signed is None:
            images = [arr @ f.T for f in self.obs_matrices]
        else:
            source, sign = self._signed
            images = [np.take(arr, s, axis=-1) * g for s, g in zip(source, sign)]
        super().update(np.concatenate(images))

    def update_from_moments(self, batch_mean: np.ndarray, batch_var: np.ndarray, batch_count: float) -> None:
        # exact symmetry (not just up to round-off) of the incoming moments keeps the running ones exactly symmetric
        super().update_from_moments(*self.symmetrize(batch_mean, batch_var), batch_count)

    def copy(self) -> SymmetricRunningMeanStd:
        return copy.deepcopy(self)

    def __setstate__(self, state: dict) -> None:  # statistics pickled before the index maps were kept
        self.__dict__.update(state)
        if "_signed" not in state:
            self._signed = _index_maps(self.obs_matrices)


class SymmetricVecNormalize(VecNormalize):
    """
    ``VecNormalize`` for equivariant policies. Plain ``VecNormalize`` breaks equivariance: its running mean of a
    mirror-symmetric task is not mirror-symmetric. Here the observation statistics are those of the observations
    together with all their group images, kept exactly in the invariant subspace after every update, so a policy
    behind this wrapper stays exactly equivariant with respect to the raw observations. Reward normalisation (a
    scalar) is unchanged. Saves and loads like ``VecNormalize`` (``SymmetricVecNormalize.load(path, venv)``). With
    ``Dict`` observations (a group acting key by key) every key of ``norm_obs_keys`` has its own symmetric statistics.

    :param venv: The vectorized environment
    :param group: Registry name or ``GroupSpec``; default: the group registered for the env id
    :param kwargs: ``VecNormalize``'s arguments (``norm_obs``, ``norm_reward``, ``clip_obs``, ``gamma``, ...)
    """

    def __init__(self, venv: VecEnv, group: GroupLike | None = None, **kwargs) -> None:
        super().__init__(venv, **kwargs)
        record, spec = component_group(group, who="SymmetricVecNormalize", env=venv, rotations=False)
        assert isinstance(spec, GroupSpec)  # rotations=False refuses the others
        group = group if group is not None else record["name"]
        if spec.keys is not None:
            spec.keys.check_space(self.observation_space, spec.name)
        elif not isinstance(self.observation_space, spaces.Box) or self.observation_space.shape != (spec.obs_dim,):
            raise ValueError(
                f"SymmetricVecNormalize with group '{spec.name}' needs flat Box observations of size {spec.obs_dim}, "
                f"got {self.observation_space}"
            )
        if not spec.obs.is_signed_permutation() and np.isfinite(self.clip_obs):
            raise ValueError(
                f"group '{spec.name}' mixes observation coordinates (not a signed permutation), and element-wise "
                "clipping does not commute with it: pass clip_obs=np.inf"
            )
        self.group = group
        self.steps = 0
        if self.norm_obs and spec.keys is None:
            # SB3 infers VecNormalize.obs_rms as a dict of RunningMeanStd from its first assignment (Dict observations)
            self.obs_rms = SymmetricRunningMeanStd(spec.obs)  # type: ignore[assignment]
        elif self.norm_obs:  # each normalised key with the group's action on it, as its own representation
            self.obs_rms = {key: SymmetricRunningMeanStd(spec.key_representation(key)) for key in self.norm_obs_keys or []}

    def step_wait(self):
        """``VecNormalize.step_wait``, refusing a NaN or infinite observation, reward or terminal observation."""
        self.steps += 1
        obs, rewards, dones, infos = self.venv.step_wait()
        try:
            if self.norm_obs:  # as for the observations: what is not normalised is passed on as it is
                _check_terminal_observations(dones, infos)
            return self._normalized_step(obs, rewards, dones, infos)
        except NonFiniteObservation as error:
            raise NonFiniteObservation(f"SymmetricVecNormalize, vectorised step {self.steps}: {error}") from None

    def _normalized_step(self, obs, rewards: np.ndarray, dones: np.ndarray, infos: list[dict]):
        """What ``VecNormalize.step_wait`` does with a step of the wrapped env (statistics, normalisation)."""
        self.old_obs, self.old_reward = obs, rewards
        if self.training and self.norm_obs and isinstance(self.obs_rms, dict):
            for key, statistics in self.obs_rms.items():
                statistics.update(obs[key])
        elif self.training and self.norm_obs:
            self.obs_rms.update(obs)
        obs = self.normalize_obs(obs)
        if self.training:
            self._update_reward(rewards)
        rewards = self.normalize_reward(rewards)
        for done, info in zip(dones, infos):
            if done and "terminal_observation" in info:
                info["terminal_observation"] = self.normalize_obs(info["terminal_observation"])
        self.returns[dones] = 0
        return obs, rewards, dones, infos

    def _update_reward(self, reward: np.ndarray) -> None:
        bad = _first_non_finite(np.asarray(reward, dtype=np.float64), "reward")
        if bad:
            raise NonFiniteObservation(
                f"{bad}: it would spoil the reward statistics for good; they are left unchanged. Find what made the env "
                "return it"
            )
        super()._update_reward(reward)

    def normalize_obs(self, obs):
        if self.norm_obs and isinstance(obs, np.ndarray):  # in training the statistics' update has checked it already
            bad = _first_non_finite(obs.reshape(len(obs), -1) if obs.ndim > 1 else obs[None], "observation")
            if bad:
                raise NonFiniteObservation(f"{bad}: refused before it reaches the policy. Find what made the env return it")
        return super().normalize_obs(obs)

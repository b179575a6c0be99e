"""
Equivariance and invariance errors of any SB3 model (on- and off-policy), plain ``MlpPolicy`` ones included. The
symmetry acts on the env's observations, so that is where the errors are measured: with a ``VecNormalize`` in the
model's env stack, the observations (as the policy receives them) are unnormalised, transformed, and normalised again.
The policy is measured in evaluation mode, as ``predict`` runs it.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping
from functools import partial
from typing import Any, cast

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

from sb3_equivariant.algorithms import algorithm_of
from sb3_equivariant.construction import component_group
from sb3_equivariant.groups import GroupLike, GroupSpec, ImageGroupSpec, RotationSpec, Symmetry

#: Random angles a continuous rotation group is measured at (seeded: the same every call), in [0, 2 pi)
ROTATION_ANGLES = 8


#: How an element moves a batch of observations (as flat arrays, or images), and its action and standard-deviation
#: matrices
Element = tuple[Callable[[np.ndarray], np.ndarray], np.ndarray, np.ndarray]


def by_matrix(matrix: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """How an observation matrix moves a batch of flat observations (last axis)."""
    return lambda raw: (raw @ matrix.T).astype(np.float32)


def measured_elements(spec: Symmetry) -> list[Element]:
    """
    The elements a model is measured against, as the move of the observations and the action and standard-deviation
    matrices: every element of a finite group (an image group's moving pixels and channels); ``ROTATION_ANGLES``
    random rotations of a continuous one (for O(2), every other one reflected).
    """
    if isinstance(spec, ImageGroupSpec):
        moves = [partial(spec.transform_obs, g) for g in range(spec.order)]
        return [(move, action, np.abs(action)) for move, action in zip(moves, spec.action.matrices)]
    if isinstance(spec, GroupSpec):
        return [
            (by_matrix(spec.obs.matrices[g]), spec.action.matrices[g], spec.abs_action.matrices[g]) for g in range(spec.order)
        ]
    assert isinstance(spec, RotationSpec)
    return [(by_matrix(e["observation"]), e["action"], e["std"]) for e in spec.sample_elements(ROTATION_ANGLES)]


def model_group(model: BaseAlgorithm, group: GroupLike | None = None) -> Symmetry:
    """
    The group to measure a model against: ``group`` if given, else the policy's own, else the env id's registered one.

    :param model: An SB3 model
    :param group: Registry name or ``GroupSpec`` (optional)
    """
    spec = getattr(model.policy, "group_spec", None)
    if group is None and spec is not None:
        return spec
    return component_group(group, who="measuring equivariance", env=model.env)[1]


Observations = np.ndarray | dict[str, np.ndarray]


def _float32(obs: Observations) -> Observations:
    """Observations (an array, or arrays by key) as float32."""
    if isinstance(obs, Mapping):
        return {key: np.asarray(value, dtype=np.float32) for key, value in obs.items()}
    return np.asarray(obs, dtype=np.float32)


def raw_space(
    model: BaseAlgorithm, spec: Symmetry
) -> tuple[Callable[[Observations], np.ndarray], Callable[[np.ndarray], Observations]]:
    """
    From the observations the policy receives to the env's, as flat arrays the group's matrices act on (a ``Dict``
    observation's keys concatenated in the group's order; images as they are), and back: ``VecNormalize``'s unnormalisation and
    normalisation when the model's env stack has one that normalises observations, else the identity.

    :param model: An SB3 model
    :param spec: The group measured against
    """
    normalizer = model.get_vec_normalize_env() if model.env is not None else None
    keys = spec.keys

    def flat(obs: Observations) -> np.ndarray:
        if keys is not None and isinstance(obs, Mapping):
            return keys.flatten(obs).astype(np.float32)
        if isinstance(spec, ImageGroupSpec):
            return np.asarray(obs, dtype=np.float32)
        return np.asarray(obs, dtype=np.float32).reshape(-1, spec.obs_dim)

    def unflat(obs: np.ndarray) -> Observations:
        return obs if keys is None else keys.unflatten(obs)

    if normalizer is None or not normalizer.norm_obs:
        return flat, lambda obs: _float32(unflat(obs))
    return (
        lambda obs: flat(normalizer.unnormalize_obs(_float32(obs))),
        lambda obs: _float32(normalizer.normalize_obs(unflat(obs))),
    )


@contextlib.contextmanager
def _measuring(model: BaseAlgorithm) -> Iterator[None]:
    """
    Within the block, no gradients and the policy in evaluation mode, as ``predict`` puts it: a network with batch
    statistics (CrossQ's) uses its running ones and leaves them as they are. Its mode is set back afterwards.
    """
    training = model.policy.training
    model.policy.set_training_mode(False)
    try:
        with th.no_grad():
            yield
    finally:
        model.policy.set_training_mode(training)


def _policy_outputs(model: BaseAlgorithm) -> Callable[[Observations], list[th.Tensor]]:
    """
    What the policy gives for a state, as its algorithm's entry says it is read: tensors that transform with ``G``
    (first) and ``abs(G)`` (second, if any).
    """
    algorithm = algorithm_of(model)
    algorithm.require("actions", "q_vector")
    if "q_vector" in algorithm.measures:
        return lambda obs: [_q_vector(model, obs)]
    return (lambda obs: _distribution_outputs(model, obs)) if algorithm.on_policy else (lambda obs: _actor_outputs(model, obs))


def _q_vector(model: BaseAlgorithm, obs: Observations) -> th.Tensor:
    """A Q-learning model's Q-values, one per action (DQN), or every quantile of each (QR-DQN: quantile, action)."""
    obs_tensor, _ = model.policy.obs_to_tensor(obs)
    network = cast(nn.Module, getattr(model.policy, "q_net", None) or model.policy.quantile_net)
    return network(obs_tensor)


def _actor_outputs(model: BaseAlgorithm, obs: Observations) -> list[th.Tensor]:
    """
    An off-policy actor's deterministic action, and its standard deviation if it is stochastic; for a policy that is
    its own actor (ARS's), the output of its network: the action, or the logits of ``Discrete`` actions.
    """
    obs_tensor, _ = model.policy.obs_to_tensor(obs)
    if not hasattr(model.policy, "actor"):
        policy: Any = model.policy  # sb3-contrib's ARSPolicy: features_extractor and action_net
        return [policy.action_net(policy.extract_features(obs_tensor, policy.features_extractor))]
    dist_params = getattr(model.policy.actor, "get_action_dist_params", None)
    outputs = [model.policy._predict(obs_tensor, deterministic=True)]
    if dist_params is not None:
        outputs.append(dist_params(obs_tensor)[1].exp())
    return outputs


def _sequence(policy: nn.Module, n: int) -> tuple[tuple[th.Tensor, th.Tensor], th.Tensor] | None:
    """
    For a recurrent policy (sb3-contrib's, with ``lstm_hidden_state_shape``), the zero state and the episode starts
    (the first step only) that make ``n`` observations one sequence; ``None`` for any other policy.
    """
    shape = getattr(policy, "lstm_hidden_state_shape", None)
    if shape is None:
        return None
    device = next(policy.parameters()).device
    zeros = th.zeros(shape, device=device)
    starts = th.zeros(n, device=device)
    starts[0] = 1.0
    return (zeros, zeros), starts


def _distribution_outputs(model: BaseAlgorithm, obs: Observations) -> list[th.Tensor]:
    """
    An actor-critic policy's distribution parameters: action probabilities (a maskable policy's without a mask), or the
    Gaussian mean and std (a recurrent policy's at every step of the observations taken as one sequence from the zero
    state).
    """
    obs_tensor, _ = model.policy.obs_to_tensor(obs)
    policy = cast(ActorCriticPolicy, model.policy)
    sequence = _sequence(policy, len(cast(np.ndarray, obs)))
    recurrent: Any = policy  # sb3-contrib's RecurrentActorCriticPolicy, which takes the state and returns the next
    distribution = (
        policy.get_distribution(obs_tensor) if sequence is None else recurrent.get_distribution(obs_tensor, *sequence)[0]
    )
    # a Categorical distribution: SB3's, or sb3-contrib's MaskableCategoricalDistribution (measured unmasked)
    inner = getattr(distribution, "distribution", None)
    if isinstance(inner, th.distributions.Categorical):
        return [inner.probs]
    if isinstance(distribution, DiagGaussianDistribution):
        return [distribution.distribution.mean, distribution.distribution.stddev]
    raise ValueError(f"policy_equivariance_error supports Categorical and diagonal Gaussian policies, not {distribution}")


def _error(got: list[th.Tensor], expected: list[th.Tensor], reps: list[np.ndarray]) -> list[float]:
    errors = []
    for value, ref, rep in zip(got, expected, reps):
        rep_t = th.tensor(rep, dtype=ref.dtype, device=ref.device)
        errors.append((value - ref @ rep_t.T).abs().mean().item())
    return errors


def policy_equivariance_error(model: BaseAlgorithm, obs: Observations, group: GroupLike | None = None) -> float:
    """
    Mean over group elements (a continuous group's at ``ROTATION_ANGLES`` random angles), states and entries of
    ``|pi(F_g s) - G_g pi(s)|``. Actor-critic
    models (PPO, A2C): the distribution's parameters (action probabilities; Gaussian mean, and standard deviation
    transformed by ``abs(G)``). Off-policy models (TD3, DDPG, SAC, TQC): the deterministic action, and for SAC/TQC the
    standard deviation too. Q-learning models (DQN, QR-DQN), whose policy is the argmax of their Q-values: the Q-values
    permuted with the actions, ``|Q(F_g s) - P_g Q(s)|`` (every quantile of them for QR-DQN). Recurrent models
    (RecurrentPPO): the observations are one sequence, in order, from the zero state, and the error is over every step.

    :param model: An SB3 model, equivariant or plain
    :param obs: Observations as the policy receives them, shape (n, obs_dim) (for ``Dict`` observations, arrays by
        key, each (n, size))
    :param group: Group to measure against (default: see ``model_group``)
    """
    spec = model_group(model, group)
    transforms = [(move, [action, std]) for move, action, std in measured_elements(spec)]
    return _transformed_policy_error(model, spec, obs, transforms)


def _transformed_policy_error(
    model: BaseAlgorithm,
    spec: Symmetry,
    obs: Observations,
    transforms: list[tuple[Callable[[np.ndarray], np.ndarray], list]],
) -> float:
    """Mean ``|pi(F s) - R pi(s)|`` over ``(F, [R for each policy output])`` pairs (``F`` a move), states and entries."""
    outputs = _policy_outputs(model)
    to_raw, to_policy = raw_space(model, spec)
    raw = to_raw(obs)
    errors = []
    with _measuring(model):
        reference = outputs(to_policy(raw))
        for move, reps in transforms:
            transformed = to_policy(move(raw))
            errors += _error(outputs(transformed), reference, reps)
    return float(np.mean(errors))


def q_invariance_error(model: BaseAlgorithm, obs: Observations, actions: np.ndarray, group: GroupLike | None = None) -> float:
    """
    Mean over group elements (see ``policy_equivariance_error``), states, critics (and quantiles) of
    ``|Q(F_g s, G_g a) - Q(s, a)|``.

    :param model: An SB3 off-policy model (TD3, DDPG, SAC, TQC), equivariant or plain
    :param obs: Observations as the critic receives them, shape (n, obs_dim) (``Dict``: arrays by key)
    :param actions: Actions as the critic receives them (SB3 scales ``Box`` actions to [-1, 1], as stored in its
        replay buffer), shape (n, action_dim)
    :param group: Group to measure against (default: see ``model_group``)
    """
    algorithm_of(model).require("q_values", "quantiles")
    spec = model_group(model, group)
    actions = np.asarray(actions, dtype=np.float32).reshape(-1, spec.action_dim)
    critic = cast(nn.Module, model.policy.critic)

    def q_values(o: Observations, a: np.ndarray) -> th.Tensor:
        out = critic(model.policy.obs_to_tensor(o)[0], th.as_tensor(a, device=model.device))
        return th.cat([q.flatten(1) for q in out], dim=1) if isinstance(out, tuple) else out.flatten(1)

    to_raw, to_policy = raw_space(model, spec)
    raw = to_raw(obs)
    errors = []
    with _measuring(model):
        reference = q_values(to_policy(raw), actions)
        for move, action_matrix, _ in measured_elements(spec):
            moved = move(raw)
            values = q_values(to_policy(moved), (actions @ action_matrix.T).astype(np.float32))
            errors.append((values - reference).abs().mean().item())
    return float(np.mean(errors))


def value_invariance_error(model: BaseAlgorithm, obs: Observations, group: GroupLike | None = None) -> float:
    """
    Mean over group elements (see ``policy_equivariance_error``) and states of ``|V(F_g s) - V(s)|``.

    :param model: An SB3 actor-critic model (PPO, A2C, RecurrentPPO: see ``policy_equivariance_error``), equivariant or
        plain
    :param obs: Observations as the policy receives them, shape (n, obs_dim) (``Dict``: arrays by key)
    :param group: Group to measure against (default: see ``model_group``)
    """
    algorithm_of(model).require("values")
    spec = model_group(model, group)
    policy = cast(ActorCriticPolicy, model.policy)
    to_raw, to_policy = raw_space(model, spec)
    raw = to_raw(obs)
    errors = []
    sequence = _sequence(policy, len(raw))

    def values_of(o: Observations) -> th.Tensor:
        obs_tensor = policy.obs_to_tensor(o)[0]
        recurrent: Any = policy  # see _distribution_outputs
        return policy.predict_values(obs_tensor) if sequence is None else recurrent.predict_values(obs_tensor, *sequence)

    with _measuring(model):
        reference = values_of(to_policy(raw))
        for move, _, _ in measured_elements(spec):
            errors.append((values_of(to_policy(move(raw))) - reference).abs().mean().item())
    return float(np.mean(errors))


def off_grid_angles(order: int, n: int = 8) -> np.ndarray:
    """
    ``n`` angles evenly spread strictly between the grid angles 0 and ``2 pi / order`` of C_N (the midpoints of
    ``n`` equal steps). One cell is enough: an exactly C_N-equivariant policy has the same error in every cell.

    :param order: N
    :param n: Number of angles
    """
    return (np.arange(n) + 0.5) / n * 2 * np.pi / order


def off_grid_equivariance_error(
    model: BaseAlgorithm, obs: Observations, angles: np.ndarray | None = None, group: GroupLike | None = None
) -> float:
    """
    How far a policy is from equivariance to the whole rotation group SO(2), not only its C_N grid: the mean over
    angles, states and entries of ``|pi(F(theta) s) - G(theta) pi(s)|``, with the same outputs as
    ``policy_equivariance_error``. For a C_N group (the rotations leave its actions unchanged) the default angles lie
    between the grid angles, where a C_N-equivariant policy is in general not equivariant; for a continuous rotation
    group (``RotationSpec``) they are ``ROTATION_ANGLES`` random angles: the error at any angle.

    :param model: An SB3 model, equivariant or plain
    :param obs: Observations as the policy receives them, shape (n, obs_dim)
    :param angles: Rotation angles in radians (default: see above)
    :param group: A rotation group, or a C_N group with a ``rotation_generator`` (default: see ``model_group``)
    """
    spec = model_group(model, group)
    if isinstance(spec, RotationSpec):
        chosen = spec.random_angles(ROTATION_ANGLES) if angles is None else np.asarray(angles, dtype=np.float64).ravel()
        elements = [spec.element(float(theta)) for theta in chosen]
        transforms = [(by_matrix(e["observation"]), [e["action"], e["std"]]) for e in elements]
        return _transformed_policy_error(model, spec, obs, transforms)
    assert isinstance(spec, GroupSpec)
    if spec.rotation_generator is None:
        raise ValueError(
            f"group '{spec.name}' is not a subgroup of a rotation group (no rotation_generator): the off-grid error "
            "is only defined for rotation groups such as 'Reacher-v5/C4' or 'Reacher-v5/SO2'"
        )
    angles = off_grid_angles(spec.order) if angles is None else np.asarray(angles, dtype=np.float64).ravel()
    identity = [spec.action.matrices[0], spec.abs_action.matrices[0]]
    transforms = [(by_matrix(spec.rotation(theta)), identity) for theta in angles]
    return _transformed_policy_error(model, spec, obs, transforms)

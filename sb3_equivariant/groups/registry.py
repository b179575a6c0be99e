"""Registry of symmetry groups by environment id (numpy only)."""

from __future__ import annotations

import numpy as np

from sb3_equivariant.groups.spec import GroupSpec

_REGISTRY: dict[str, GroupSpec] = {}


def register_group(env_id: str, spec: GroupSpec, overwrite: bool = False) -> None:
    """
    Register a group under an environment id (or any name), so that ``get_group`` and ``policy_kwargs`` find it.

    :param env_id: Registry name, usually the Gymnasium id (``"CartPole-v1"``); ``"Env-v0/C4"`` style names
        select one of several groups of an env
    :param spec: The group
    :param overwrite: Replace an existing entry instead of raising
    """
    if not isinstance(spec, GroupSpec):
        raise TypeError(f"register_group needs a GroupSpec, got {type(spec).__name__}")
    if env_id in _REGISTRY and not overwrite:
        raise ValueError(f"a group is already registered as '{env_id}'; pass overwrite=True to replace it")
    _REGISTRY[env_id] = spec


def list_groups() -> list[str]:
    """Names of all registered groups, sorted."""
    return sorted(_REGISTRY)


def get_group(env_id: str) -> GroupSpec:
    """
    The group registered under a name.

    :param env_id: Registry name (usually a Gymnasium env id)
    """
    try:
        return _REGISTRY[env_id]
    except KeyError:
        raise KeyError(
            f"no symmetry group is registered for '{env_id}'. Registered: {', '.join(list_groups())}. "
            "Define one with GroupSpec(...) or GroupSpec.from_generators(...), then either "
            f"register_group('{env_id}', spec) or pass policy_kwargs=dict(group=spec)"
        ) from None


def resolve_group(group: str | GroupSpec) -> GroupSpec:
    """
    A ``GroupSpec`` from a registry name or a spec.

    :param group: Registry name or ``GroupSpec``
    """
    if isinstance(group, GroupSpec):
        return group
    if isinstance(group, str):
        return get_group(group)
    raise TypeError(f"group must be a registry name or a GroupSpec, got {type(group).__name__}")


def _register_builtins() -> None:
    mirror4 = -np.eye(4)
    cartpole = GroupSpec(
        [np.eye(4), mirror4],
        [np.eye(2), np.array([[0.0, 1.0], [1.0, 0.0]])],
        action_type="discrete",
        name="CartPole-v1",
        # CartPole's simulator state is its observation: (x, x_dot, theta, theta_dot)
        state_matrices=[np.eye(4), mirror4],
        simulator="classic",
    )
    register_group("CartPole-v1", cartpole)
    for version in ("v4", "v5"):
        # qpos = (slider, hinge), qvel = their velocities; the observation is (qpos, qvel)
        spec = GroupSpec(
            [np.eye(4), mirror4],
            [np.eye(1), -np.eye(1)],
            action_type="box",
            name=f"InvertedPendulum-{version}",
            state_matrices=[np.eye(4), mirror4],
            simulator="mujoco",
        )
        register_group(f"InvertedPendulum-{version}", spec)


_register_builtins()

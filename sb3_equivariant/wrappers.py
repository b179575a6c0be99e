"""Gymnasium wrappers for symmetry experiments."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from sb3_equivariant.groups import GroupSpec, group_for
from sb3_equivariant.groups.simulator import Simulator


class OneSideReset(gym.Wrapper):
    """
    Restrict initial states to one side of a mirror: after ``reset``, a state on the other side (by the sign of one
    observation coordinate that the mirror negates) is replaced by its mirror image, set in the simulator. With the
    same reset seed, ``side=+1`` and ``side=-1`` give exactly mirrored initial states.

    :param env: The environment (its group must carry simulator-state matrices)
    :param side: +1 or -1: the sign the coordinate must have
    :param coordinate: Observation coordinate that decides the side (default: the first one the mirror negates)
    :param group: Registry name or ``GroupSpec`` (default: the env id's); its element ``element`` is the mirror
    :param element: Index of the mirror (an element of order 2) in the group
    """

    def __init__(
        self,
        env: gym.Env,
        side: int = 1,
        coordinate: int | None = None,
        group: str | GroupSpec | None = None,
        element: int = 1,
    ) -> None:
        super().__init__(env)
        spec = group_for(group, None if env.spec is None else env.spec.id, "OneSideReset")
        if spec.state is None or spec.simulator is None:
            raise ValueError(f"group '{spec.name}' has no simulator-state matrices: OneSideReset cannot mirror a state")
        if side not in (1, -1):
            raise ValueError(f"side must be +1 or -1, got {side}")
        mirror = spec.obs.matrices[element]
        if not np.allclose(mirror @ mirror, np.eye(spec.obs_dim)):
            raise ValueError(f"element {element} of group '{spec.name}' is not a mirror (its square is not the identity)")
        negated = [i for i in range(spec.obs_dim) if np.isclose(mirror[i, i], -1.0)]
        if coordinate is None:
            if not negated:
                raise ValueError(f"element {element} of group '{spec.name}' negates no coordinate: pass coordinate=")
            coordinate = negated[0]
        if coordinate not in negated:
            raise ValueError(f"the mirror does not negate observation coordinate {coordinate}; it negates {negated}")
        self.side, self.coordinate = side, coordinate
        self._state_mirror = spec.state.matrices[element]
        self._simulator = Simulator(env, spec.simulator, spec.state_angles)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        if obs[self.coordinate] * self.side < 0:
            self._simulator.set_state(self._state_mirror @ self._simulator.get_state())
            obs = self._simulator.observe().astype(self.observation_space.dtype)
        return obs, info

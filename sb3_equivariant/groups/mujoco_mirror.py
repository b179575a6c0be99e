"""
Mirror symmetries of articulated MuJoCo bodies, derived from the model (numpy and mujoco, no torch).

A mirror is a reflection of space through coordinate planes, ``x -> D x`` with ``D = diag(r)`` and each ``r_i = +-1``
(``r = (1, -1, 1)`` for the sagittal plane of a body walking along x), combined with the exchange of each body with its
mirror image. ``D = I`` is a pure exchange: Walker2d's two legs sit in the same plane and swap without any reflection.

The derivation pairs the model's parts and gives each quantity its rule:

- **bodies**: the world with itself; each body with the child of its parent's partner whose frame (position,
  orientation) and geoms (type, size, position, axes) are the mirror image of its own. Where several children fit
  (the legs of a planar walker), the one named as its left/right counterpart (``thigh`` / ``thigh_left``,
  ``right_shin`` / ``left_shin``). Names are never trusted alone: Ant's ``front_right_leg`` is the mirror image of
  ``back_leg``, not of ``front_left_leg``.
- **joints**: in the order of their bodies. A hinge's axis is a pseudo-vector, ``a -> det(D) D a``, a slide's a vector,
  ``a -> D a``; the partner's axis is then ``s`` times that, and its coordinate is ``s`` times this one's (``s = +-1``).
  A free or ball joint's position is a vector, its quaternion ``(w, v) -> (w, det(D) D v)``; its angular velocity (in
  the body's frame) a pseudo-vector and its linear velocity (free joints, world frame) a vector.
- **actuators** that drive joints: with the partner joint's actuator, the control scaled by ``s`` times the ratio of
  their gears (equal gears in magnitude, so that the action matrix is a signed permutation).
- **observation blocks**, each with its rule (``OBSERVATIONS``): ``qpos`` and ``qvel`` (and ``qfrc_actuator``, a
  generalised force: like ``qvel``) by the joint rules; per-body ``cinert`` (inertia tensor ``D I D``, mass times
  centre ``D (m c)``, mass), ``cvel`` (angular velocity a pseudo-vector, linear a vector) and ``cfrc_ext`` (torque a
  pseudo-vector, force a vector), with the bodies exchanged.

The simulator-state transform is the same joint map on ``concatenate(qpos, qvel)``, so that ``check_symmetry`` can
step mirrored copies and measure how exact the result is: contacts, friction and geometry the derivation does not
compare may make a mirror approximate, or no symmetry at all.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import numpy as np

from sb3_equivariant.groups.spec import GroupSpec

if TYPE_CHECKING:
    from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

#: Geometric tolerance of the pairing (MuJoCo's compiled models keep positions to float64 round-off)
TOLERANCE = 1e-6
_SIDES = ("left", "right")


class MirrorError(ValueError):
    """The model has no mirror image of one of its parts under the given reflection."""


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


class Reflection:
    """
    The rules by which a reflection ``D = diag(r)`` acts on each kind of quantity, as per-entry signs.

    :param signs: ``r``, three entries of +1 or -1
    """

    def __init__(self, signs: Sequence[float]) -> None:
        r = np.asarray(signs, dtype=np.float64)
        if r.shape != (3,) or not np.all(np.abs(r) == 1):
            raise ValueError(f"a reflection is given by three signs (+1 or -1), got {signs!r}")
        self.r = r
        self.det = float(np.prod(r))

    @property
    def vector(self) -> np.ndarray:
        """Positions, linear velocities, forces."""
        return self.r

    @property
    def pseudo_vector(self) -> np.ndarray:
        """Angular velocities, torques, rotation axes."""
        return self.det * self.r

    @property
    def quaternion(self) -> np.ndarray:
        """An orientation ``(w, x, y, z)``: the reflected rotation ``D R D`` has axis ``det(D) D a``."""
        return np.concatenate([[1.0], self.pseudo_vector])

    @property
    def inertia(self) -> np.ndarray:
        """MuJoCo's symmetric tensor entries ``(xx, yy, zz, xy, xz, yz)`` of ``D I D``."""
        r = self.r
        return np.array([1.0, 1.0, 1.0, r[0] * r[1], r[0] * r[2], r[1] * r[2]])

    @property
    def body_inertia(self) -> np.ndarray:
        """``cinert``: the inertia tensor, mass times centre of mass (a vector), mass."""
        return np.concatenate([self.inertia, self.vector, [1.0]])

    @property
    def motion(self) -> np.ndarray:
        """``cvel``: angular velocity, then linear velocity."""
        return np.concatenate([self.pseudo_vector, self.vector])

    @property
    def force(self) -> np.ndarray:
        """``cfrc_ext``: torque, then force."""
        return np.concatenate([self.pseudo_vector, self.vector])

    def rotation(self, quat: np.ndarray) -> np.ndarray:
        """The reflected frame orientation ``D R D`` of a quaternion, as a matrix."""
        d = np.diag(self.r)
        return d @ _quat_to_matrix(quat) @ d


def _side_names(name: str) -> set[str]:
    """The names a body's left/right counterpart may have: ``right_x`` for ``left_x``; ``x_left`` for ``x``, and back."""
    tokens = name.split("_")
    found = [side for side in _SIDES if side in tokens]
    if not found:
        return {f"{name}_{side}" for side in _SIDES} | {f"{side}_{name}" for side in _SIDES}
    side = found[0]
    other = _SIDES[1 - _SIDES.index(side)]
    swapped = "_".join(other if token == side else token for token in tokens)
    dropped = "_".join(token for token in tokens if token != side)
    return {swapped, dropped}


def _same_axes(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two frames have the same axes, each up to its direction (the geoms MuJoCo has are symmetric so)."""
    return all(
        np.allclose(a[:, k], b[:, k], atol=TOLERANCE) or np.allclose(a[:, k], -b[:, k], atol=TOLERANCE) for k in range(3)
    )


class _Model:
    """The parts of a compiled ``mujoco.MjModel`` the derivation reads."""

    def __init__(self, model) -> None:
        self.m = model
        self.body_names = [model.body(i).name for i in range(model.nbody)]
        self.joint_names = [model.joint(j).name for j in range(model.njnt)]

    def children(self, body: int) -> list[int]:
        return [b for b in range(1, self.m.nbody) if self.m.body_parentid[b] == body]

    def joints(self, body: int) -> list[int]:
        start, count = int(self.m.body_jntadr[body]), int(self.m.body_jntnum[body])
        return list(range(start, start + count)) if count > 0 else []

    def geoms(self, body: int) -> list[int]:
        start, count = int(self.m.body_geomadr[body]), int(self.m.body_geomnum[body])
        return list(range(start, start + count)) if count > 0 else []

    def body_label(self, body: int) -> str:
        return self.body_names[body] or f"body {body} (child of {self.body_names[self.m.body_parentid[body]] or 'world'})"


def _mirrors(model: _Model, reflection: Reflection, body: int, image: int) -> bool:
    """Whether ``image`` is where the reflection puts ``body``: its frame and every geom, in order."""
    m, r = model.m, reflection.r
    if not np.allclose(m.body_pos[image], r * m.body_pos[body], atol=TOLERANCE):
        return False
    if not np.allclose(_quat_to_matrix(m.body_quat[image]), reflection.rotation(m.body_quat[body]), atol=TOLERANCE):
        return False
    geoms, images = model.geoms(body), model.geoms(image)
    if len(geoms) != len(images):
        return False
    for g, h in zip(geoms, images, strict=True):
        if m.geom_type[g] != m.geom_type[h] or not np.allclose(m.geom_size[g], m.geom_size[h], atol=TOLERANCE):
            return False
        if not np.allclose(m.geom_pos[h], r * m.geom_pos[g], atol=TOLERANCE):
            return False
        if not _same_axes(_quat_to_matrix(m.geom_quat[h]), reflection.rotation(m.geom_quat[g])):
            return False
    return True


def pair_bodies(model: _Model, reflection: Reflection) -> list[int]:
    """Each body's mirror image (a permutation of the body ids that is its own inverse)."""
    partner = [0] * model.m.nbody
    for body in range(1, model.m.nbody):  # MuJoCo numbers parents before their children
        parent_image = partner[model.m.body_parentid[body]]
        candidates = [c for c in model.children(parent_image) if _mirrors(model, reflection, body, c)]
        if len(candidates) > 1:
            named = [c for c in candidates if model.body_names[c] in _side_names(model.body_names[body])]
            candidates = named if len(named) == 1 else [body] if body in candidates else candidates
        if len(candidates) != 1:
            what = "none of the children" if not candidates else f"{len(candidates)} children and no left/right name"
            raise MirrorError(
                f"{model.body_label(body)} has no unique mirror image under the reflection r={reflection.r.tolist()}: "
                f"{what} of {model.body_label(parent_image) if parent_image else 'the world'} fit its frame and geoms"
            )
        partner[body] = candidates[0]
    for body, image in enumerate(partner):
        if partner[image] != body:
            raise MirrorError(
                f"the pairing of bodies is not a mirror: {model.body_label(body)} -> "
                f"{model.body_label(image)} -> {model.body_label(partner[image])}"
            )
    return partner


#: A physical parameter of a part and of its mirror image: description, the model's array, the part's index, the
#: image's index, and the map from the part's value to the value the image must have
PairedParameter = tuple[str, np.ndarray, Any, Any, Callable[[np.ndarray], np.ndarray]]


def _same(value: np.ndarray) -> np.ndarray:
    """A parameter the image has unchanged."""
    return np.asarray(value)


def _mirrored(sign: float) -> Callable[[np.ndarray], np.ndarray]:
    """A range, mirrored (negated and reversed) for a negative sign."""
    return _same if sign > 0 else lambda value: -value[::-1]


def _scaled(sign: float) -> Callable[[np.ndarray], np.ndarray]:
    """A position, times the sign."""
    return lambda value: sign * value


class MujocoMirror:
    """
    The mirror of a MuJoCo model as signed permutations of ``qpos``, ``qvel``, the controls and the bodies.

    :param model: A compiled ``mujoco.MjModel``
    :param reflection: The reflection of space, e.g. ``Reflection((1, -1, 1))``
    """

    def __init__(self, model, reflection: Reflection) -> None:
        self.model = _Model(model)
        self.reflection = reflection
        self.body_partner = pair_bodies(self.model, reflection)
        self.qpos = np.zeros((model.nq, model.nq))
        self.qvel = np.zeros((model.nv, model.nv))
        self.joint_partner: list[int] = [0] * model.njnt
        self.joint_sign: list[float] = [1.0] * model.njnt
        for body, image in enumerate(self.body_partner):
            joints, images = self.model.joints(body), self.model.joints(image)
            if len(joints) != len(images):
                raise MirrorError(
                    f"{self.model.body_label(body)} has {len(joints)} joints, its mirror image "
                    f"{self.model.body_label(image)} {len(images)}"
                )
            for j, k in zip(joints, images, strict=True):
                self._pair_joint(j, k)
        self.action = self._actuators()

    def _pair_joint(self, j: int, k: int) -> None:
        import mujoco

        m, rule = self.model.m, self.reflection
        names = f"joint {self.model.joint_names[j]!r} and its mirror image {self.model.joint_names[k]!r}"
        joint_type = int(m.jnt_type[j])
        if joint_type != int(m.jnt_type[k]):
            raise MirrorError(f"{names} are of different types")
        if not np.allclose(m.jnt_pos[k], rule.vector * m.jnt_pos[j], atol=TOLERANCE):
            raise MirrorError(f"{names} are not at mirrored positions")
        qj, qk, vj, vk = m.jnt_qposadr[j], m.jnt_qposadr[k], m.jnt_dofadr[j], m.jnt_dofadr[k]
        if joint_type == mujoco.mjtJoint.mjJNT_FREE:
            self.qpos[qk : qk + 7, qj : qj + 7] = np.diag(np.concatenate([rule.vector, rule.quaternion]))
            self.qvel[vk : vk + 6, vj : vj + 6] = np.diag(np.concatenate([rule.vector, rule.pseudo_vector]))
            sign = 1.0
        elif joint_type == mujoco.mjtJoint.mjJNT_BALL:
            self.qpos[qk : qk + 4, qj : qj + 4] = np.diag(rule.quaternion)
            self.qvel[vk : vk + 3, vj : vj + 3] = np.diag(rule.pseudo_vector)
            sign = 1.0
        else:
            axis = (rule.pseudo_vector if joint_type == mujoco.mjtJoint.mjJNT_HINGE else rule.vector) * m.jnt_axis[j]
            sign = float(np.dot(axis, m.jnt_axis[k]))
            if not np.isclose(abs(sign), 1.0, atol=TOLERANCE):
                raise MirrorError(
                    f"{names} have axes {m.jnt_axis[j].tolist()} and {m.jnt_axis[k].tolist()}, which "
                    f"the reflection r={rule.r.tolist()} does not map onto each other"
                )
            sign = float(np.sign(sign))
            self.qpos[qk, qj] = sign
            self.qvel[vk, vj] = sign
        self.joint_partner[j], self.joint_sign[j] = k, sign

    def _actuators(self) -> np.ndarray:
        import mujoco

        m = self.model.m
        driving: dict[int, int] = {}
        for i in range(m.nu):
            if m.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_JOINT:
                raise MirrorError(
                    f"actuator {m.actuator(i).name or i} does not drive a joint; only joint actuators are mirrored"
                )
            driving[int(m.actuator_trnid[i, 0])] = i
        action = np.zeros((m.nu, m.nu))
        for i in range(m.nu):
            joint = int(m.actuator_trnid[i, 0])
            image_joint = self.joint_partner[joint]
            if image_joint not in driving:
                raise MirrorError(
                    f"joint {self.model.joint_names[joint]!r} is actuated, its mirror image "
                    f"{self.model.joint_names[image_joint]!r} is not"
                )
            image = driving[image_joint]
            gear, image_gear = m.actuator_gear[i, 0], m.actuator_gear[image, 0]
            if not np.isclose(abs(gear), abs(image_gear)):
                raise MirrorError(
                    f"the actuators of joints {self.model.joint_names[joint]!r} and "
                    f"{self.model.joint_names[image_joint]!r} have gears {gear} and {image_gear}"
                )
            action[image, i] = self.joint_sign[joint] * np.sign(gear * image_gear)
        return action

    def _paired_parameters(self) -> Iterator[PairedParameter]:
        """
        Each physical parameter of a part and of its mirror image, once per pair: its description, the model's array,
        the part's index, the image's index, and the map from the part's value to the value the image must have (an
        involution: ranges mirror with the joint's or actuator's sign).
        """
        yield from self._body_parameters()
        yield from self._joint_parameters()
        yield from self._actuator_parameters()

    def _body_parameters(self) -> Iterator[PairedParameter]:
        """Masses and inertias of each pair of bodies, and the contact parameters of their geoms."""
        m = self.model.m
        for body, image in enumerate(self.body_partner):
            if image < body:
                continue
            names = f"{self.model.body_label(body)} / {self.model.body_label(image)}"
            yield f"{names} mass", m.body_mass, body, image, _same
            yield f"{names} principal inertia", m.body_inertia, body, image, _same
            for g, h in zip(self.model.geoms(body), self.model.geoms(image), strict=True):
                for field in ("friction", "contype", "conaffinity", "condim", "solref", "solimp", "margin", "gap", "priority"):
                    yield f"{names} geom {m.geom(g).name or g} {field}", getattr(m, f"geom_{field}"), g, h, _same

    def _joint_parameters(self) -> Iterator[PairedParameter]:
        """Stiffness, the degrees of freedom's damping, armature and friction loss, ranges and spring positions."""
        import mujoco

        m = self.model.m
        for j, k in enumerate(self.joint_partner):
            if k < j:
                continue
            names, sign = f"joint {self.model.joint_names[j]} / {self.model.joint_names[k]}", self.joint_sign[j]
            yield f"{names} stiffness", m.jnt_stiffness, j, k, _same
            joint_type = mujoco.mjtJoint(int(m.jnt_type[j]))
            n = {mujoco.mjtJoint.mjJNT_FREE: 6, mujoco.mjtJoint.mjJNT_BALL: 3}.get(joint_type, 1)  # degrees of freedom
            dofs, images = slice(m.jnt_dofadr[j], m.jnt_dofadr[j] + n), slice(m.jnt_dofadr[k], m.jnt_dofadr[k] + n)
            for field in ("damping", "armature", "frictionloss"):
                yield f"{names} {field}", getattr(m, f"dof_{field}"), dofs, images, _same
            if joint_type in (mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE):  # ranges and spring positions mirror
                if m.jnt_limited[j] or m.jnt_limited[k]:
                    yield f"{names} range (mirrored)", m.jnt_range, j, k, _mirrored(sign)
                yield f"{names} spring position (mirrored)", m.qpos_spring, m.jnt_qposadr[j], m.jnt_qposadr[k], _scaled(sign)

    def _actuator_parameters(self) -> Iterator[PairedParameter]:
        """The control range of each pair of actuators."""
        m = self.model.m
        for i in range(m.nu):
            image = int(np.flatnonzero(self.action[:, i])[0])
            if image < i:
                continue
            names = f"actuator {m.actuator(i).name or i} / {m.actuator(image).name or image}"
            yield f"{names} control range (mirrored)", m.actuator_ctrlrange, i, image, _mirrored(self.action[image, i])

    def asymmetries(self) -> list[str]:
        """
        The physical parameters in which a part differs from its mirror image (masses, joint stiffness, damping,
        armature, friction loss, ranges and spring positions, geom contact parameters, control ranges): what the
        pairing does not compare and ``check_symmetry`` then measures. Each pair once, as ``what: expected vs found``.
        """
        found = []
        for what, values, part, image, image_of in self._paired_parameters():
            expected, value = image_of(values[part]), values[image]
            if not np.allclose(expected, value, atol=TOLERANCE):
                found.append(f"{what}: {np.round(expected, 6).tolist()} vs {np.round(value, 6).tolist()}")
        return found

    def symmetrize(self) -> list[str]:
        """
        Remove the ``asymmetries`` from the model, in place: of each pair, the part first in the model's order takes
        the parameters of its mirror image (mirrored where they mirror). Then only what the model's pairing cannot
        see (contacts, round-off) keeps the mirror from being exact.

        :return: The ``asymmetries`` that were removed
        """
        removed = self.asymmetries()
        for _, values, part, image, image_of in self._paired_parameters():
            values[part] = image_of(values[image])
        return removed

    @property
    def state(self) -> np.ndarray:
        """The map of the simulator state ``concatenate(qpos, qvel)``."""
        nq, nv = self.qpos.shape[0], self.qvel.shape[0]
        state = np.zeros((nq + nv, nq + nv))
        state[:nq, :nq], state[nq:, nq:] = self.qpos, self.qvel
        return state

    def bodies(self, first: int, signs: np.ndarray) -> np.ndarray:
        """The map of a per-body block (bodies ``first`` on, each with the per-entry ``signs``), bodies exchanged."""
        n = len(self.body_partner) - first
        exchange = np.zeros((n, n))
        for body in range(first, len(self.body_partner)):
            image = self.body_partner[body]
            if image < first:
                raise MirrorError(f"{self.model.body_label(body)} is observed, its mirror image is not")
            exchange[image - first, body - first] = 1.0
        return np.kron(exchange, np.diag(signs))


def _restricted(matrix: np.ndarray, start: int, what: str) -> np.ndarray:
    """The map of entries ``start:`` of a vector, which must not mix with the entries before them."""
    if np.any(matrix[start:, :start]) or np.any(matrix[:start, start:]):
        raise MirrorError(f"the mirror mixes the {what} entries left out of the observation with those in it")
    return matrix[start:, start:]


def _qpos_start(env) -> int:
    planar = {"Walker2dEnv", "HopperEnv", "HalfCheetahEnv"}  # x only; the others leave out x and y
    return (1 if type(env).__name__ in planar else 2) if env._exclude_current_positions_from_observation else 0


def _locomotion(env, mirror: MujocoMirror) -> list[np.ndarray]:
    """``qpos`` (less the excluded position coordinates) and ``qvel``: Walker2d, Swimmer, Hopper, HalfCheetah."""
    return [_restricted(mirror.qpos, _qpos_start(env), "qpos"), mirror.qvel]


def _ant(env, mirror: MujocoMirror) -> list[np.ndarray]:
    """Ant: ``qpos``, ``qvel``, then the (clipped) ``cfrc_ext`` of every body but the world."""
    blocks = _locomotion(env, mirror)
    if env._include_cfrc_ext_in_observation:
        blocks.append(mirror.bodies(1, mirror.reflection.force))
    return blocks


def _humanoid(env, mirror: MujocoMirror) -> list[np.ndarray]:
    """The humanoids: ``qpos``, ``qvel``, ``cinert``, ``cvel``, ``qfrc_actuator`` (not the root's), ``cfrc_ext``."""
    rule = mirror.reflection
    blocks = _locomotion(env, mirror)
    if env._include_cinert_in_observation:
        blocks.append(mirror.bodies(1, rule.body_inertia))
    if env._include_cvel_in_observation:
        blocks.append(mirror.bodies(1, rule.motion))
    if env._include_qfrc_actuator_in_observation:
        blocks.append(_restricted(mirror.qvel, 6, "qfrc_actuator"))
    if env._include_cfrc_ext_in_observation:
        blocks.append(mirror.bodies(1, rule.force))
    return blocks


#: Per env class, the observation blocks in the order ``_get_obs`` concatenates them (gymnasium v5)
OBSERVATIONS: dict[str, Callable[[object, MujocoMirror], list[np.ndarray]]] = {
    "Walker2dEnv": _locomotion,
    "SwimmerEnv": _locomotion,
    "HopperEnv": _locomotion,
    "HalfCheetahEnv": _locomotion,
    "AntEnv": _ant,
    "HumanoidEnv": _humanoid,
    "HumanoidStandupEnv": _humanoid,
}


def _block_diagonal(blocks: list[np.ndarray]) -> np.ndarray:
    n = sum(len(b) for b in blocks)
    out, at = np.zeros((n, n)), 0
    for b in blocks:
        out[at : at + len(b), at : at + len(b)] = b
        at += len(b)
    return out


def _derive(env_id: str, reflection: Sequence[float], env_kwargs: dict) -> tuple[MujocoMirror, np.ndarray]:
    """The mirror of an env's model and its observation matrix."""
    env = gym.make(env_id, **env_kwargs)
    try:
        unwrapped = cast("MujocoEnv", env.unwrapped)
        env_class = type(unwrapped).__name__
        if env_class not in OBSERVATIONS:
            raise MirrorError(f"{env_id} ({env_class}) has no known observation layout; known: {', '.join(OBSERVATIONS)}")
        mirror = MujocoMirror(unwrapped.model, Reflection(reflection))
        obs = _block_diagonal(OBSERVATIONS[env_class](unwrapped, mirror))
        shape = env.observation_space.shape
        assert shape is not None, "MuJoCo envs observe a Box"
        obs_dim = shape[0]
        if obs.shape[0] != obs_dim:
            raise MirrorError(f"{env_id}: the observation blocks have {obs.shape[0]} entries, its observations {obs_dim}")
    finally:
        env.close()
    return mirror, obs


def mirror_asymmetries(env_id: str, reflection: Sequence[float], **env_kwargs) -> list[str]:
    """
    The physical parameters of an env's model that differ between mirror images (``MujocoMirror.asymmetries``).

    :param env_id: As for ``mirror_group``
    :param reflection: As for ``mirror_group``
    :param env_kwargs: As for ``mirror_group``
    """
    return _derive(env_id, reflection, env_kwargs)[0].asymmetries()


def make_symmetric(env: gym.Env, reflection: Sequence[float]) -> list[str]:
    """
    Remove the physical asymmetries between mirror images from a made MuJoCo env's model, in place
    (``MujocoMirror.symmetrize``: of each pair, the part first in the model's order takes its image's parameters), to
    measure a mirror without the model's own asymmetries, e.g. ``check_symmetry(env, "Humanoid-v5")``.

    :param env: A gymnasium MuJoCo env (wrapped or not)
    :param reflection: As for ``mirror_group``
    :return: The asymmetries that were removed (``mirror_asymmetries``' descriptions)
    """
    return MujocoMirror(cast("MujocoEnv", env.unwrapped).model, Reflection(reflection)).symmetrize()


def mirror_group(env_id: str, reflection: Sequence[float], name: str | None = None, **env_kwargs) -> GroupSpec:
    """
    The mirror group (identity and one mirror) of a MuJoCo walker, derived from its model: observation, action and
    simulator-state matrices. ``MirrorError`` (a ``ValueError``) names the part that has no mirror image.

    :param env_id: A gymnasium MuJoCo env whose class is in ``OBSERVATIONS`` (made once to read its model)
    :param reflection: The signs ``r`` of the reflection of space, ``(1, -1, 1)`` for ``y -> -y``, ``(1, 1, 1)`` for a
        pure exchange of left and right
    :param name: Registry name of the group (default: the env id)
    :param env_kwargs: Passed to ``gymnasium.make`` (observation options change the blocks)
    """
    mirror, obs = _derive(env_id, reflection, env_kwargs)
    obs_dim = len(obs)
    if np.array_equal(obs, np.eye(obs_dim)) and np.array_equal(mirror.action, np.eye(len(mirror.action))):
        raise MirrorError(
            f"{env_id} has no mirror symmetry under the reflection r={list(reflection)}: every body is its own mirror "
            "image and no coordinate changes, so the group would be trivial"
        )
    return GroupSpec(
        [np.eye(obs_dim), obs],
        [np.eye(len(mirror.action)), mirror.action],
        action_type="box",
        name=name or env_id,
        state_matrices=[np.eye(len(mirror.state)), mirror.state],
        simulator="mujoco",
    )

"""Small groups used across the tests: (name, GroupSpec) with assorted representations."""

import numpy as np

from sb3_equivariant.groups import GroupSpec

ROT90 = np.array([[0.0, -1.0], [1.0, 0.0]])
REFLECT = np.diag([1.0, -1.0])
SWAP = np.array([[0.0, 1.0], [1.0, 0.0]])
CYCLE3 = np.roll(np.eye(3), 1, axis=0)


def rotation(angle: float) -> np.ndarray:
    return np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])


def zoo() -> dict[str, GroupSpec]:
    return {
        "trivial": GroupSpec.trivial_group(3, 2),
        "C2-signflip": GroupSpec([np.eye(3), -np.eye(3)], [np.eye(1), -np.eye(1)]),
        "C2-swap": GroupSpec([np.eye(2), SWAP], [np.eye(2), SWAP], action_type="discrete"),
        "C3-cycle": GroupSpec.from_generators([CYCLE3], [CYCLE3], action_type="discrete"),
        "C4-rotation": GroupSpec.from_generators([ROT90], [ROT90]),
        "D4-plane": GroupSpec.from_generators([ROT90, REFLECT], [ROT90, REFLECT]),
        # 45 degree rotations are not signed permutations: this exercises the dense (einsum) assembly
        "C8-rotation-obs": GroupSpec.from_generators([rotation(np.pi / 4)], [np.eye(1)]),
    }

"""Symmetry groups of environments (finite and continuous), their representations and the registry (numpy only)."""

from sb3_equivariant.groups.check import SymmetryReport, check_symmetry
from sb3_equivariant.groups.image import ImageGroupSpec
from sb3_equivariant.groups.registry import find_group, get_group, list_groups, register_group, resolve_group
from sb3_equivariant.groups.representation import Representation, regular_representation
from sb3_equivariant.groups.rotation import RotationSpec
from sb3_equivariant.groups.spec import GroupSpec
from sb3_equivariant.groups.symmetry import GroupLike, GroupRecord, Symmetry

__all__ = [
    "GroupLike",
    "GroupRecord",
    "GroupSpec",
    "ImageGroupSpec",
    "Representation",
    "RotationSpec",
    "Symmetry",
    "SymmetryReport",
    "check_symmetry",
    "find_group",
    "get_group",
    "list_groups",
    "register_group",
    "regular_representation",
    "resolve_group",
]

"""Symmetry groups of environments (finite and continuous), their representations and the registry (numpy only)."""

from sb3_equivariant.groups.check import SymmetryReport, check_symmetry
from sb3_equivariant.groups.registry import find_group, get_group, group_for, list_groups, register_group, resolve_group
from sb3_equivariant.groups.representation import Representation, regular_representation
from sb3_equivariant.groups.rotation import RotationSpec
from sb3_equivariant.groups.spec import GroupSpec

__all__ = [
    "GroupSpec",
    "Representation",
    "RotationSpec",
    "SymmetryReport",
    "check_symmetry",
    "find_group",
    "get_group",
    "group_for",
    "list_groups",
    "register_group",
    "regular_representation",
    "resolve_group",
]

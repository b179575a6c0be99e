"""Equivariant torch layers (no SB3 here)."""

from sb3_equivariant.nn.linear import EquivariantLinear
from sb3_equivariant.nn.mlp import EquivariantMLP, hidden_channels, set_weight_cache
from sb3_equivariant.nn.symmetrizer import equivariant_basis, invariant_basis

__all__ = [
    "EquivariantLinear",
    "EquivariantMLP",
    "equivariant_basis",
    "hidden_channels",
    "invariant_basis",
    "set_weight_cache",
]

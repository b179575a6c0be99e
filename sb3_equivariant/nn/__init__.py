"""Equivariant torch layers (no SB3 here)."""

from sb3_equivariant.groups.symmetrizer import equivariant_basis, invariant_basis
from sb3_equivariant.nn.affine import AffineSpec, EquivariantMaps, set_weight_cache
from sb3_equivariant.nn.draws import skipped_draws
from sb3_equivariant.nn.frame import CanonicalFrame, FramedHead, FramedNetwork, PairTurn, share_frames
from sb3_equivariant.nn.linear import EquivariantLinear
from sb3_equivariant.nn.lstm import EquivariantLSTM
from sb3_equivariant.nn.mlp import EquivariantMLP, hidden_channels
from sb3_equivariant.nn.relaxed import ResidualPathway
from sb3_equivariant.nn.renorm import EquivariantBatchRenorm, RenormMLP, RenormSettings

__all__ = [
    "AffineSpec",
    "CanonicalFrame",
    "EquivariantBatchRenorm",
    "EquivariantLSTM",
    "EquivariantLinear",
    "EquivariantMLP",
    "EquivariantMaps",
    "FramedHead",
    "FramedNetwork",
    "PairTurn",
    "RenormMLP",
    "RenormSettings",
    "ResidualPathway",
    "equivariant_basis",
    "hidden_channels",
    "invariant_basis",
    "set_weight_cache",
    "share_frames",
    "skipped_draws",
]

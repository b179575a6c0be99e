"""Exact bases of equivariant linear maps between two representations (computed once per block, cached)."""

from __future__ import annotations

import numpy as np

from sb3_equivariant.groups import Representation

# Columns whose residual norm falls below this (relative to the largest column) are linearly dependent.
_RANK_TOL = 1e-9
_CACHE: dict[tuple[bytes, bytes], np.ndarray] = {}


def _orthonormal_columns(matrix: np.ndarray) -> np.ndarray:
    """
    Orthonormal basis of the column space, by modified Gram-Schmidt (twice) over the columns in order.

    Deterministic, and for a symmetrised signed-permutation basis it returns the orbit sums themselves:
    every entry of a basis element then has the same magnitude, so group actions on the weights are exact.
    """
    scale = np.linalg.norm(matrix, axis=0).max(initial=0.0)
    basis: list[np.ndarray] = []
    for column in matrix.T:
        v = column.copy()
        norm = np.linalg.norm(v)
        if norm <= _RANK_TOL * max(scale, 1.0):
            continue
        for _ in range(2):
            for b in basis:
                v -= (b @ v) * b
        if np.linalg.norm(v) <= _RANK_TOL * norm * 1e3:
            continue
        basis.append(v / np.linalg.norm(v))
    return np.stack(basis, axis=1) if basis else np.zeros((matrix.shape[0], 0))


def equivariant_basis(rep_in: Representation, rep_out: Representation) -> np.ndarray:
    """
    Orthonormal basis of ``{W : G_g W = W F_g for all g}`` for ``F = rep_in`` and ``G = rep_out``.

    It is the range of the symmetrizer ``S(W) = 1/|G| sum_g G_g^T W F_g`` applied to the standard basis; the result
    is cached per pair of representations and never depends on random numbers.

    :param rep_in: Representation on the input space (dimension d_in)
    :param rep_out: Representation on the output space (dimension d_out), of the same group
    :return: Array (K, d_out, d_in) of basis matrices, orthonormal in the Frobenius inner product
    """
    if rep_in.order != rep_out.order or not np.array_equal(rep_in.table, rep_out.table):
        raise ValueError(f"representations '{rep_in.name}' and '{rep_out.name}' belong to different groups")
    key = (rep_in.key, rep_out.key)
    if key not in _CACHE:
        d_in, d_out = rep_in.dim, rep_out.dim
        # Row-major vec: vec(G^T W F) = (G^T kron F^T) vec(W); the symmetrizer is the mean over the group.
        projector = np.zeros((d_out * d_in, d_out * d_in))
        for f, g in zip(rep_in.matrices, rep_out.matrices):
            projector += np.kron(g.T, f.T)
        projector /= rep_in.order
        basis = _orthonormal_columns(projector).T.reshape(-1, d_out, d_in)
        basis.setflags(write=False)
        _CACHE[key] = basis
    return _CACHE[key]


def invariant_basis(rep: Representation) -> np.ndarray:
    """
    Orthonormal basis of the invariant vectors ``{b : G_g b = b for all g}``, e.g. for biases.

    :param rep: The representation
    :return: Array (K, dim)
    """
    return equivariant_basis(rep.trivial(), rep)[:, :, 0]

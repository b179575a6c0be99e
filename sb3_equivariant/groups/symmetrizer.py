"""
Exact bases of equivariant linear maps between two representations (computed once per pair, cached).

For signed-permutation representations the basis is made of orbit sums: the group acts on the index pairs (a, b) of
a weight block, and every orbit on which no element maps a pair to minus itself gives one basis element, with
entries +-1 on the orbit. These are built directly from the orbits, in O(|G| d_out d_in). Other orthogonal
representations are split into the coordinate blocks the group keeps apart, and the symmetrizer is projected per
pair of blocks. Either way the basis elements come in the order of their first non-zero entry (row-major), each
positive there.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np

from sb3_equivariant.groups.representation import Representation

# Columns whose residual norm falls below this (relative to the largest column) are linearly dependent.
_RANK_TOL = 1e-9
_CACHE: dict[tuple[bytes, bytes], np.ndarray] = {}
_SPARSE_CACHE: dict[tuple[bytes, bytes], SparseBasis | None] = {}


@dataclass(frozen=True)
class SparseBasis:
    """
    A basis whose elements have disjoint supports, stored as one block: entry (a, b) of the block belongs to basis
    element ``element[a, b]`` with value ``value[a, b]`` (0 where no equivariant map reaches the entry), so that a
    block ``sum_k c_k V_k`` is ``c[element] * value``.

    :param element: Basis element of each entry, shape (d_out, d_in)
    :param value: Value of each entry in its element, shape (d_out, d_in)
    :param size: Number of basis elements
    """

    element: np.ndarray
    value: np.ndarray
    size: int

    def dense(self) -> np.ndarray:
        """The basis as an array (size, d_out, d_in)."""
        basis = np.zeros((self.size, *self.element.shape))
        a, b = np.nonzero(self.value)
        basis[self.element[a, b], a, b] = self.value[a, b]
        return basis


def _check_same_group(rep_in: Representation, rep_out: Representation) -> None:
    if rep_in.order != rep_out.order or not np.array_equal(rep_in.table, rep_out.table):
        raise ValueError(f"representations '{rep_in.name}' and '{rep_out.name}' belong to different groups")


def _signed_permutation_action(rep: Representation) -> tuple[np.ndarray, np.ndarray]:
    """``(target, sign)``, each (order, dim), with ``M_g e_j = sign[g, j] e_{target[g, j]}``."""
    permutations = rep.signed_permutations()
    assert permutations is not None, "only signed-permutation representations have an orbit basis"
    source, sign = permutations  # (M_g x)_i = sign[g, i] x[source[g, i]]: column source[g, i] -> row i
    target = np.argsort(source, axis=1)
    return target, np.take_along_axis(sign, target, axis=1)


def _orbit_basis(rep_in: Representation, rep_out: Representation) -> SparseBasis:
    """
    The orbit sums of signed-permutation representations, entries +-1. The group maps pair ``p = (a, b)`` to
    ``(target_out(a), target_in(b))`` with sign ``sign_out(a) sign_in(b)``; an equivariant weight takes the value of
    its orbit's first pair times that sign, and is zero on an orbit where some element maps a pair to minus itself.
    """
    d_out, d_in = rep_out.dim, rep_in.dim
    t_out, s_out = _signed_permutation_action(rep_out)
    t_in, s_in = _signed_permutation_action(rep_in)
    image = (t_out[:, :, None] * d_in + t_in[:, None, :]).reshape(rep_in.order, -1)
    sign = (s_out[:, :, None] * s_in[:, None, :]).reshape(rep_in.order, -1)
    pairs = np.arange(d_out * d_in)
    first = image.argmin(axis=0)  # an element that takes each pair to the first pair of its orbit
    representative = image[first, pairs]
    value = sign[first, pairs]
    cancels = ((image == pairs) & (sign < 0)).any(axis=0)
    value[cancels[representative]] = 0.0
    kept = value != 0
    firsts, element = np.unique(representative[kept], return_inverse=True)
    elements = np.zeros(d_out * d_in, dtype=np.int64)
    elements[kept] = element
    return SparseBasis(elements.reshape(d_out, d_in), value.reshape(d_out, d_in), len(firsts))


def _orthonormal_columns(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Orthonormal basis of the column space by Gram-Schmidt over the columns in order (each column orthogonalised
    twice against the basis so far, as two matrix-vector products), and the index of the column that gave each
    element. Deterministic.
    """
    scale = np.linalg.norm(matrix, axis=0).max(initial=0.0)
    basis = np.zeros((matrix.shape[0], min(matrix.shape)))
    pivots: list[int] = []
    for j, column in enumerate(matrix.T):
        norm = np.linalg.norm(column)
        if norm <= _RANK_TOL * max(scale, 1.0):
            continue
        q = basis[:, : len(pivots)]
        v = column - q @ (q.T @ column)
        v -= q @ (q.T @ v)
        if np.linalg.norm(v) <= _RANK_TOL * norm * 1e3:
            continue
        basis[:, len(pivots)] = v / np.linalg.norm(v)
        pivots.append(j)
    return basis[:, : len(pivots)], np.array(pivots, dtype=np.int64)


def _block_basis(rep_in: Representation, rep_out: Representation) -> np.ndarray:
    """
    The orthonormal basis for general orthogonal representations, one pair of coordinate blocks at a time: the
    equivariant maps between direct sums are the direct sum of those between their blocks, and each block pair's
    projector is ``(|A| |B|)^2`` instead of ``(d_out d_in)^2``.
    """
    d_out, d_in = rep_out.dim, rep_in.dim
    blocks_in, blocks_out = (
        [np.flatnonzero(labels == k) for k in range(labels.max(initial=-1) + 1)]
        for labels in (rep_in.orbits(), rep_out.orbits())
    )
    elements, firsts = [], []
    for rows in blocks_out:
        g_block = rep_out.matrices[:, rows][:, :, rows]
        for cols in blocks_in:
            f_block = rep_in.matrices[:, cols][:, :, cols]
            # Row-major vec: vec(G^T W F) = (G^T kron F^T) vec(W); the symmetrizer is the mean over the group.
            # a sum over the (never empty) group: an array, not sum's start value 0
            projector = cast(np.ndarray, sum(np.kron(g.T, f.T) for f, g in zip(f_block, g_block))) / rep_in.order
            basis, pivots = _orthonormal_columns(projector)
            for v, pivot in zip(basis.T, pivots):
                element = np.zeros((d_out, d_in))
                element[np.ix_(rows, cols)] = v.reshape(len(rows), len(cols))
                elements.append(element)
                firsts.append(rows[pivot // len(cols)] * d_in + cols[pivot % len(cols)])
    order = np.argsort(firsts, kind="stable")
    return np.stack([elements[k] for k in order]) if elements else np.zeros((0, d_out, d_in))


def sparse_basis(rep_in: Representation, rep_out: Representation) -> SparseBasis | None:
    """
    The basis as disjoint supports with entries +-1 (orbit sums), or ``None`` if the representations are not both
    signed permutations; cached.

    :param rep_in: Representation on the input space
    :param rep_out: Representation on the output space, of the same group
    """
    _check_same_group(rep_in, rep_out)
    key = (rep_in.key, rep_out.key)
    if key not in _SPARSE_CACHE:
        if not (rep_in.is_signed_permutation() and rep_out.is_signed_permutation()):
            _SPARSE_CACHE[key] = None
            return None
        basis = _orbit_basis(rep_in, rep_out)
        for array in (basis.element, basis.value):
            array.setflags(write=False)
        _SPARSE_CACHE[key] = basis
    return _SPARSE_CACHE[key]


def equivariant_basis(rep_in: Representation, rep_out: Representation) -> np.ndarray:
    """
    Orthonormal basis of ``{W : G_g W = W F_g for all g}`` for ``F = rep_in`` and ``G = rep_out``.

    It spans the range of the symmetrizer ``S(W) = 1/|G| sum_g G_g^T W F_g``: orbit sums for signed permutations,
    Gram-Schmidt of the symmetrizer's columns per pair of coordinate blocks otherwise. The result is cached per pair
    of representations and never depends on random numbers.

    :param rep_in: Representation on the input space (dimension d_in)
    :param rep_out: Representation on the output space (dimension d_out), of the same group
    :return: Array (K, d_out, d_in) of basis matrices, orthonormal in the Frobenius inner product
    """
    _check_same_group(rep_in, rep_out)
    key = (rep_in.key, rep_out.key)
    if key not in _CACHE:
        sparse = sparse_basis(rep_in, rep_out)
        if sparse is None:
            basis = _block_basis(rep_in, rep_out)
        else:
            basis = sparse.dense()
            basis /= np.sqrt(np.abs(basis).sum(axis=(1, 2), keepdims=True))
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

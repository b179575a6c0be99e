"""Real orthogonal representations of a finite group, as stacks of matrices (numpy only)."""

from __future__ import annotations

import numpy as np

#: Absolute tolerance used to compare representation matrices (they hold small integers or cosines).
MATRIX_ATOL = 1e-6


def is_signed_permutation(matrix: np.ndarray, allow_signs: bool = True) -> bool:
    """
    Whether a square matrix has exactly one non-zero entry per row and column, equal to +1 (or -1 if allowed).

    :param matrix: Square matrix
    :param allow_signs: Accept -1 entries (signed permutation) or not (permutation)
    """
    values = np.abs(matrix) if allow_signs else matrix
    ones = np.isclose(values, 1.0, atol=MATRIX_ATOL)
    zeros = np.isclose(matrix, 0.0, atol=MATRIX_ATOL)
    if not np.all(ones | zeros):
        return False
    return bool(np.all(ones.sum(axis=0) == 1) and np.all(ones.sum(axis=1) == 1))


def _as_signed_permutation(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """``(source, sign)`` with ``(M x)_i = sign_i x_source[i]`` if ``M`` is a signed permutation, else ``None``."""
    if not is_signed_permutation(matrix):
        return None
    source = np.argmax(np.abs(matrix), axis=1)
    return source, np.sign(matrix[np.arange(len(matrix)), source])


def signed_permutations(stack: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """
    ``(source, sign)``, each (n, dim) integers, with ``(M_k x)_i = sign[k, i] x[source[k, i]]`` if every matrix of the
    stack is a signed permutation, else ``None``.

    :param stack: Matrices, shape (n, dim, dim)
    """
    return _stacked([_as_signed_permutation(m) for m in stack])


def _stacked(parts: list[tuple[np.ndarray, np.ndarray] | None]) -> tuple[np.ndarray, np.ndarray] | None:
    present = [part for part in parts if part is not None]
    if len(present) != len(parts):
        return None
    return np.stack([p[0] for p in present]), np.stack([p[1] for p in present]).astype(np.int64)


class Representation:
    """
    A real orthogonal representation of a finite group: one matrix per group element, in the group's element order.

    :param matrices: Array of shape (n_elements, dim, dim)
    :param table: The group's multiplication table, ``table[i, j]`` is the index of ``g_i g_j``
    :param name: Short name used in messages
    """

    def __init__(self, matrices: np.ndarray, table: np.ndarray, name: str) -> None:
        self.matrices = np.array(matrices, dtype=np.float64)
        self.matrices.setflags(write=False)
        self.table = table
        self.name = name
        self._signed_permutations: list[tuple[np.ndarray, np.ndarray] | None] | None = None

    @property
    def dim(self) -> int:
        """Dimension of the vector space the group acts on."""
        return int(self.matrices.shape[1])

    @property
    def order(self) -> int:
        """Number of group elements."""
        return int(self.matrices.shape[0])

    @property
    def key(self) -> bytes:
        """A hashable identity of the matrices, for caches."""
        return self.matrices.tobytes() + str(self.matrices.shape).encode()

    def character(self) -> np.ndarray:
        """Traces of the matrices, one per element."""
        return np.trace(self.matrices, axis1=1, axis2=2)

    def _signed_permutation_parts(self) -> list[tuple[np.ndarray, np.ndarray] | None]:
        """Each matrix as ``(source, sign)`` if it is a signed permutation (else ``None``), computed once."""
        parts = self._signed_permutations
        if parts is None:
            parts = self._signed_permutations = [_as_signed_permutation(m) for m in self.matrices]
        return parts

    def is_signed_permutation(self) -> bool:
        """Whether every matrix is a signed permutation."""
        return all(part is not None for part in self._signed_permutation_parts())

    def signed_permutations(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The matrices as ``signed_permutations`` gives them (``(source, sign)``), or ``None`` if one is not."""
        return _stacked(self._signed_permutation_parts())

    def apply(self, element: int, x: np.ndarray) -> np.ndarray:
        """
        The matrix of ``element`` applied to a batch of vectors (last axis), in ``x``'s dtype. A signed permutation is
        applied as one: indexing and signs, exact and without a matrix product (whose threaded BLAS is slow on busy
        cores).

        :param element: Index of the group element
        :param x: Vectors, shape (..., dim)
        """
        x = np.asarray(x)
        indexed = self._signed_permutation_parts()[element]
        if indexed is None:
            return (x @ self.matrices[element].T).astype(x.dtype)
        source, sign = indexed
        return x[..., source] * sign.astype(x.dtype)

    def orbits(self) -> np.ndarray:
        """
        Label of each coordinate's orbit: coordinates that some element maps onto each other (a non-zero entry links
        them) share a label, numbered 0, 1, ... in order of first appearance.
        """
        label = np.arange(self.dim)
        for m in self.matrices:
            for i, j in zip(*np.nonzero(np.abs(m) > MATRIX_ATOL)):
                a, b = label[i], label[j]
                label[label == max(a, b)] = min(a, b)
        return np.unique(label, return_inverse=True)[1]

    def abs(self) -> Representation:
        """Element-wise absolute value (a permutation representation when this one is a signed permutation one)."""
        if not self.is_signed_permutation():
            raise ValueError(f"abs() of representation '{self.name}' needs signed permutation matrices")
        return Representation(np.abs(self.matrices), self.table, f"abs({self.name})")

    def direct_sum(self, other: Representation) -> Representation:
        """Block-diagonal sum: the group acting on the concatenation of both vectors."""
        if other.order != self.order:
            raise ValueError(f"cannot sum representations of groups of order {self.order} and {other.order}")
        n, d1, d2 = self.order, self.dim, other.dim
        out = np.zeros((n, d1 + d2, d1 + d2))
        out[:, :d1, :d1] = self.matrices
        out[:, d1:, d1:] = other.matrices
        return Representation(out, self.table, f"{self.name}+{other.name}")

    def copies(self, n: int) -> Representation:
        """``n`` copies side by side (copy-major: entry ``i * dim + j`` is entry ``j`` of copy ``i``), ``kron(I_n, M)``."""
        if n == 1:
            return self
        return Representation(np.stack([np.kron(np.eye(n), m) for m in self.matrices]), self.table, f"{n}x {self.name}")

    def regular(self) -> Representation:
        """The regular representation of the group: permutation matrices with ``P_h e_g = e_{hg}``."""
        return regular_representation(self.table)

    def trivial(self) -> Representation:
        """The one-dimensional trivial representation of the group."""
        return Representation(np.ones((self.order, 1, 1)), self.table, "trivial")

    def __repr__(self) -> str:
        return f"Representation(name={self.name!r}, order={self.order}, dim={self.dim})"


def regular_representation(table: np.ndarray) -> Representation:
    """
    Regular representation from a multiplication table.

    :param table: ``table[h, g]`` is the index of ``h g``
    """
    n = table.shape[0]
    matrices = np.zeros((n, n, n))
    for h in range(n):
        matrices[h, table[h], np.arange(n)] = 1.0
    return Representation(matrices, table, "regular")

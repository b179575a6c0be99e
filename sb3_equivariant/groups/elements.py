"""How a finite group's matrices are checked and closed: validation, multiplication table, closure (numpy only)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sb3_equivariant.groups.representation import MATRIX_ATOL, is_signed_permutation, signed_permutations


def as_matrices(matrices: Sequence[np.ndarray] | np.ndarray, what: str) -> list[np.ndarray]:
    """The matrices as float64 arrays, checked: square, all of one shape, at least one (``what`` names them)."""
    out: list[np.ndarray] = []
    for i, m in enumerate(matrices):
        m = np.asarray(m, dtype=np.float64)
        if m.ndim != 2 or m.shape[0] != m.shape[1]:
            raise ValueError(f"{what} matrix of element {i} has shape {m.shape}; expected a square matrix")
        if out and m.shape != out[0].shape:
            raise ValueError(f"{what} matrix of element {i} has shape {m.shape}, but element 0 has shape {out[0].shape}")
        out.append(m)
    if not out:
        raise ValueError(f"no {what} matrices given: a group has at least the identity element")
    return out


def _check_orthogonal(stacks: dict[str, np.ndarray], name: str) -> None:
    """Every matrix of every space is orthogonal (signed permutations are, without a product)."""
    for what, stack in stacks.items():
        eye = np.eye(stack.shape[1])
        for i, m in enumerate(stack):
            if not is_signed_permutation(m) and not np.allclose(m @ m.T, eye, atol=MATRIX_ATOL):
                raise ValueError(f"group '{name}': {what} matrix of element {i} is not orthogonal (M M^T != I)")


def _check_action_matrices(actions: np.ndarray, name: str, action_type: str) -> None:
    """``Box`` action matrices are signed permutations, ``Discrete`` ones permutations."""
    for i, m in enumerate(actions):
        if action_type == "box" and not is_signed_permutation(m):
            raise ValueError(
                f"group '{name}': action matrix of element {i} is not a signed permutation; Box actions need "
                "signed permutations (one +1 or -1 per row and column) so that clipping and tanh commute with them"
            )
        if action_type == "discrete" and not is_signed_permutation(m, allow_signs=False):
            raise ValueError(
                f"group '{name}': action matrix of element {i} is not a permutation matrix; Discrete actions "
                "are permuted, so each row and column needs exactly one 1"
            )


def _check_identity_first(stacks: dict[str, np.ndarray], name: str, n: int) -> None:
    """Element 0, and no other before it, has every matrix equal to the identity."""
    identity = [i for i in range(n) if all(np.allclose(s[i], np.eye(s.shape[1]), atol=MATRIX_ATOL) for s in stacks.values())]
    if not identity:
        raise ValueError(f"group '{name}': missing identity (no element has all matrices equal to I)")
    if identity[0] != 0:
        raise ValueError(f"group '{name}': element 0 is not the identity (element {identity[0]} is); put it first")


def _check_distinct(stacks: dict[str, np.ndarray], name: str, n: int) -> None:
    """No two elements have all their matrices equal."""
    flat = np.concatenate([s.reshape(n, -1) for s in stacks.values()], axis=1)
    for i in range(n):
        same = np.flatnonzero(np.all(np.isclose(flat[i + 1 :], flat[i], atol=MATRIX_ATOL), axis=1))
        if len(same):
            raise ValueError(f"group '{name}': elements {i} and {i + 1 + same[0]} are equal; list each once")


def validate_matrices(stacks: dict[str, np.ndarray], name: str, action_type: str) -> None:
    """
    ``ValueError`` naming the element and the space of the matrix unless every matrix is orthogonal, ``Box`` action
    matrices are signed permutations and ``Discrete`` ones permutations, element 0 is the identity and no two
    elements are equal.

    :param stacks: The matrices of each space (``"observation"``, ``"action"``, ``"simulator-state"``; an image group's
        ``"grid"``, ``"channel"``, ``"action"``), (n, d, d) each
    :param name: The group, for messages
    :param action_type: ``"box"`` or ``"discrete"``
    """
    n = len(next(iter(stacks.values())))
    _check_orthogonal(stacks, name)
    _check_action_matrices(stacks["action"], name, action_type)
    _check_identity_first(stacks, name, n)
    _check_distinct(stacks, name, n)


def multiplication_table(stacks: dict[str, np.ndarray], name: str) -> np.ndarray:
    """
    The table ``table[i, j]`` (the index of ``g_i g_j``) that the matrices of every space agree on; ``ValueError`` when
    the elements are not closed or the spaces disagree.

    :param stacks: The matrices of each space, (n, d, d) each
    :param name: The group, for messages
    """
    n = len(next(iter(stacks.values())))
    # signed permutations compose as index maps (O(dim) a product, exact); others as matrices
    composed = {what: signed_permutations(stack) for what, stack in stacks.items()}

    def find(what: str, i: int, j: int) -> set[int]:
        permutations = composed[what]
        if permutations is not None:
            source, sign = permutations
            product = source[j][source[i]], sign[i] * sign[j][source[i]]
            same = (source == product[0]).all(axis=1) & (sign == product[1]).all(axis=1)
            return set(np.flatnonzero(same).tolist())
        stack = stacks[what]
        return set(np.flatnonzero(np.all(np.isclose(stack, stack[i] @ stack[j], atol=MATRIX_ATOL), axis=(1, 2))).tolist())

    table = np.zeros((n, n), dtype=np.int64)
    for i in range(n):
        for j in range(n):
            matches = None
            for what in stacks:
                found = find(what, i, j)
                if not found:
                    raise ValueError(
                        f"group '{name}': not closed: the product of the {what} matrices of elements {i} and {j} "
                        "is not among the elements; add it or build the spec with GroupSpec.from_generators"
                    )
                matches = found if matches is None else matches & found
            if not matches:
                raise ValueError(
                    f"group '{name}': observation and action matrices have inconsistent multiplication tables: "
                    f"the product of elements {i} and {j} is a different element for each kind of matrix"
                )
            table[i, j] = min(matches)
    return table


def closure(generators: list[list[np.ndarray]], name: str, max_order: int) -> list[tuple[np.ndarray, ...]]:
    """
    Every product of the generators, the identity first, as one tuple of matrices (one per space) per element;
    ``ValueError`` for a generator that is not orthogonal or a group larger than ``max_order``.

    :param generators: Per space, the matrix of each generator
    :param name: The group, for messages
    :param max_order: Largest group accepted
    """
    for matrices in generators:
        for i, m in enumerate(matrices):
            if not np.allclose(m @ m.T, np.eye(len(m)), atol=MATRIX_ATOL):
                raise ValueError(f"group '{name}': generator {i} is not orthogonal (M M^T != I)")
    elements = [tuple(np.eye(len(matrices[0])) for matrices in generators)]
    frontier = list(elements)
    while frontier:
        new = []
        for element in frontier:
            for g in range(len(generators[0])):
                product = tuple(matrices[g] @ element[t] for t, matrices in enumerate(generators))
                if not any(all(np.allclose(a, b, atol=MATRIX_ATOL) for a, b in zip(product, e)) for e in elements):
                    elements.append(product)
                    new.append(product)
                    if len(elements) > max_order:
                        raise ValueError(
                            f"group '{name}': the generators give more than max_order={max_order} elements; "
                            "check them (an irrational rotation generates an infinite group) or raise max_order"
                        )
        frontier = new
    return elements

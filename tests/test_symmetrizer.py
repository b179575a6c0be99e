"""
The equivariant bases: dimension, constraint and orthonormality, determinism and caching, the orbit sums of
signed permutations against the dense projectors they replace, and refusals.
"""

import numpy as np
import pytest
from groups_zoo import zoo

from sb3_equivariant.groups import Representation, get_group
from sb3_equivariant.groups.symmetrizer import sparse_basis
from sb3_equivariant.nn import equivariant_basis, invariant_basis

GROUPS = zoo()


def projector_basis(rep_in, rep_out) -> np.ndarray:
    """
    The reference: the symmetrizer as one dense (d_out d_in)^2 projector, Gram-Schmidt over its columns in order
    (each column orthogonalised twice against the basis so far, one basis vector at a time).
    """
    d_in, d_out = rep_in.dim, rep_out.dim
    projector = sum(np.kron(g.T, f.T) for f, g in zip(rep_in.matrices, rep_out.matrices)) / rep_in.order
    scale = np.linalg.norm(projector, axis=0).max(initial=0.0)
    basis = []
    for column in projector.T:
        v, norm = column.copy(), np.linalg.norm(column)
        if norm <= 1e-9 * max(scale, 1.0):
            continue
        for _ in range(2):
            for b in basis:
                v -= (b @ v) * b
        if np.linalg.norm(v) > 1e-6 * norm:
            basis.append(v / np.linalg.norm(v))
    return np.array(basis).reshape(-1, d_out, d_in)


def random_reps(spec, seed: int) -> dict[str, Representation]:
    """Representations of the group of a spec: signed permutations and general orthogonal ones, in random bases."""
    rng = np.random.default_rng(seed)
    signed = spec.obs.direct_sum(spec.regular).direct_sum(spec.action)
    d = signed.dim
    p = np.eye(d)[rng.permutation(d)] * rng.choice([-1.0, 1.0], size=d)  # a random signed permutation
    q, _ = np.linalg.qr(rng.normal(size=(d, d)))  # a random rotation
    return {
        "signed": Representation(p @ signed.matrices @ p.T, spec.table, "signed"),
        "rotated": Representation(q @ signed.matrices @ q.T, spec.table, "rotated"),
        "regular": spec.regular,
        "trivial": spec.trivial,
    }


def rep_pairs(spec):
    reps = {"obs": spec.obs, "action": spec.action, "regular": spec.regular, "trivial": spec.trivial}
    reps["obs+action"] = spec.obs.direct_sum(spec.action)
    return [(a, b, reps[a], reps[b]) for a in reps for b in reps]


@pytest.mark.parametrize("name", GROUPS)
def test_basis_dimension_constraint_and_orthonormality(name):
    spec = GROUPS[name]
    for _, _, rep_in, rep_out in rep_pairs(spec):
        basis = equivariant_basis(rep_in, rep_out)
        expected = np.mean(rep_out.character() * rep_in.character())
        assert basis.shape == (round(expected), rep_out.dim, rep_in.dim)
        for v in basis:
            for f, g in zip(rep_in.matrices, rep_out.matrices):
                np.testing.assert_allclose(g @ v, v @ f, atol=1e-12)
        gram = np.einsum("kab,lab->kl", basis, basis)
        np.testing.assert_allclose(gram, np.eye(len(basis)), atol=1e-12)


def test_basis_is_deterministic_and_cached():
    spec = GROUPS["D4-plane"]
    first = equivariant_basis(spec.obs, spec.regular)
    assert equivariant_basis(spec.obs, spec.regular) is first
    # a fresh computation (new representation objects, same matrices) gives the same numbers
    from sb3_equivariant.groups import Representation

    fresh = equivariant_basis(
        Representation(spec.obs.matrices.copy() + 0.0, spec.table, "copy"),
        Representation(spec.regular.matrices, spec.table, "r"),
    )
    np.testing.assert_array_equal(fresh, first)


def test_signed_permutation_bases_are_orbit_sums():
    # every entry of a basis element has the same magnitude: group actions on the weights are exact
    spec = GROUPS["D4-plane"]
    for _, _, rep_in, rep_out in rep_pairs(spec):
        for v in equivariant_basis(rep_in, rep_out):
            magnitudes = np.abs(v[v != 0])
            assert np.ptp(magnitudes) == 0


def test_invariant_basis():
    spec = GROUPS["C4-rotation"]
    assert invariant_basis(spec.obs).shape == (0, 2)  # no non-zero vector of the plane is rotation invariant
    regular = invariant_basis(spec.regular)
    np.testing.assert_allclose(regular, np.full((1, 4), 0.5))
    assert invariant_basis(GROUPS["C2-signflip"].obs).shape == (0, 3)


def test_the_largest_dense_basis_here_is_exactly_equivariant():
    """C8's regular representation and plane, a dense (not signed-permutation) basis, its size the characters' product."""
    spec = GROUPS["C8-rotation-obs"]
    rep_in, rep_out = spec.regular.direct_sum(spec.obs), spec.regular.direct_sum(spec.trivial)
    basis = equivariant_basis(rep_in, rep_out)
    assert len(basis) == round(np.mean(rep_out.character() * rep_in.character()))
    for f, g in zip(rep_in.matrices, rep_out.matrices):
        np.testing.assert_allclose(g @ basis, basis @ f, atol=1e-12)


def test_different_groups_rejected():
    with pytest.raises(ValueError, match="different groups"):
        equivariant_basis(GROUPS["C4-rotation"].obs, GROUPS["C3-cycle"].regular)


def built_in_reps():
    for name in ("CartPole-v1", "Walker2d-v5", "Ant-v5", "Reacher-v5/C4", "Reacher-v5/C8", "Acrobot-v1"):
        spec = get_group(name)
        yield name, {"obs": spec.obs, "action": spec.action, "regular": spec.regular, "trivial": spec.trivial}
    for name, spec in GROUPS.items():
        yield f"zoo {name}", {"obs": spec.obs, "action": spec.action, "regular": spec.regular, "trivial": spec.trivial}
    for seed in range(3):
        yield f"random D4 {seed}", random_reps(GROUPS["D4-plane"], seed)
        yield f"random C3 {seed}", random_reps(GROUPS["C3-cycle"], seed)


@pytest.mark.parametrize(("name", "reps"), list(built_in_reps()), ids=[name for name, _ in built_in_reps()])
def test_bases_equal_the_dense_projectors(name, reps):
    """The same elements in the same order (orbit sums exactly; other bases to round-off), each exactly equivariant."""
    for rep_in in reps.values():
        for rep_out in reps.values():
            if rep_in.dim * rep_out.dim > 500:  # the reference's projector: (d_out d_in)^2 entries
                continue
            basis, reference = equivariant_basis(rep_in, rep_out), projector_basis(rep_in, rep_out)
            assert basis.shape == reference.shape, (name, rep_in.name, rep_out.name)
            np.testing.assert_allclose(basis, reference, atol=1e-10, err_msg=f"{name}: {rep_in.name} -> {rep_out.name}")
            sparse = sparse_basis(rep_in, rep_out)
            assert (sparse is None) == (not (rep_in.is_signed_permutation() and rep_out.is_signed_permutation()))
            if sparse is not None:  # orbit sums: entries +-1 on each orbit
                np.testing.assert_array_equal(sparse.dense(), np.sign(reference.round(12)))
            for f, g in zip(rep_in.matrices, rep_out.matrices):  # every element exactly equivariant
                np.testing.assert_allclose(g @ basis, basis @ f, atol=1e-12)


def test_large_signed_permutation_bases_are_built_from_orbits():
    """
    Humanoid-v5's observations (348 coordinates) to the regular representation, to themselves, and actions: the dense
    projector of obs -> obs alone would have 121104^2 entries.
    """
    spec = get_group("Humanoid-v5")
    rng = np.random.default_rng(0)
    for rep_in, rep_out in ((spec.obs, spec.regular), (spec.regular, spec.action), (spec.obs, spec.obs)):
        sparse = sparse_basis(rep_in, rep_out)
        assert sparse.size == round(np.mean(rep_out.character() * rep_in.character()))
        weight = rng.normal(size=sparse.size)[sparse.element] * sparse.value  # any coefficients: an equivariant weight
        for f, g in zip(rep_in.matrices, rep_out.matrices):
            np.testing.assert_array_equal(g @ weight, weight @ f)

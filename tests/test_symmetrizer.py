import time

import numpy as np
import pytest
from groups_zoo import zoo

from sb3_equivariant.nn import equivariant_basis, invariant_basis

GROUPS = zoo()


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


def test_basis_construction_time():
    # a generous bound on the largest block used here (C8 regular), timed in the benchmark for real
    spec = GROUPS["C8-rotation-obs"]
    start = time.perf_counter()
    equivariant_basis(spec.regular.direct_sum(spec.obs), spec.regular.direct_sum(spec.trivial))
    assert time.perf_counter() - start < 5.0


def test_different_groups_rejected():
    with pytest.raises(ValueError, match="different groups"):
        equivariant_basis(GROUPS["C4-rotation"].obs, GROUPS["C3-cycle"].regular)

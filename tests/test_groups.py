"""Tests of ``GroupSpec`` validation, construction from generators, representations and the registry."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from sb3_equivariant.groups import GroupSpec, Representation, get_group, list_groups, register_group, resolve_group
from sb3_equivariant.groups import registry as registry_module

I1, I2, I4 = np.eye(1), np.eye(2), np.eye(4)
SWAP = np.array([[0.0, 1.0], [1.0, 0.0]])
ROT90 = np.array([[0.0, -1.0], [1.0, 0.0]])
FLIP_Y = np.diag([1.0, -1.0])


def rotation(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


@pytest.fixture
def d4() -> GroupSpec:
    """The dihedral group of the square, acting on 2D observations and 2D Box actions."""
    return GroupSpec.from_generators([ROT90, FLIP_Y], [ROT90, FLIP_Y], action_type="box", name="D4")


@pytest.fixture
def clean_registry():
    """Restore the registry after the test, whatever it registered."""
    saved = dict(registry_module._REGISTRY)
    yield
    registry_module._REGISTRY.clear()
    registry_module._REGISTRY.update(saved)


# ----------------------------------------------------------------------------- validation errors
@pytest.mark.parametrize(
    "obs, actions, action_type, match",
    [
        ([-I2], [-I1], "box", "missing identity"),
        ([FLIP_Y, I2], [-I1, I1], "box", "element 0 is not the identity"),
        ([I2, ROT90], [I1, -I1], "box", "not closed"),
        ([I2, 2 * I2], [I1, -I1], "box", "observation matrix of element 1 is not orthogonal"),
        ([I2, -I2], [I1, 2 * I1], "box", "action matrix of element 1 is not orthogonal"),
        ([np.ones((2, 3))], [I1], "box", r"shape \(2, 3\); expected a square matrix"),
        ([I2, -np.eye(3)], [I1, -I1], "box", "element 1 has shape .*but element 0 has shape"),
        ([I2, -I2], [I1], "box", "differing element counts"),
        ([I2, -I2], [I2, rotation(np.pi / 4)], "box", "not a signed permutation"),
        ([I2, -I2], [I2, -I2], "discrete", "not a permutation matrix"),
        ([I2, -I2, -I2], [I1, -I1, -I1], "box", "elements 1 and 2 are equal"),
    ],
)
def test_validation_errors(obs, actions, action_type, match):
    with pytest.raises(ValueError, match=match):
        GroupSpec(obs, actions, action_type=action_type)


def test_inconsistent_multiplication_tables():
    # Each kind of matrix is closed on its own, but the products disagree: (F_1 F_2 = F_3, G_1 G_2 = G_1)
    obs = [I2, np.diag([-1.0, 1.0]), np.diag([1.0, -1.0]), -I2]
    actions = [I2, SWAP, I2, I2]
    with pytest.raises(ValueError, match="inconsistent multiplication tables"):
        GroupSpec(obs, actions, action_type="discrete")


def test_rotated_box_actions_from_generators():
    # A 45 degree rotation closes to C8, but its action matrices are not signed permutations
    with pytest.raises(ValueError, match="not a signed permutation"):
        GroupSpec.from_generators([rotation(np.pi / 4)], [rotation(np.pi / 4)], action_type="box")


def test_from_generators_past_max_order():
    # A rotation by 1 radian generates an infinite group (the closure is quadratic, so keep max_order small)
    with pytest.raises(ValueError, match="more than max_order=64 elements"):
        GroupSpec.from_generators([rotation(1.0)], [-I1], max_order=64)
    with pytest.raises(ValueError, match="max_order=4"):
        GroupSpec.from_generators([rotation(2 * np.pi / 8)], [I1], max_order=4)


def test_other_constructor_errors():
    with pytest.raises(ValueError, match="action_type"):
        GroupSpec([I2], [I1], action_type="continuous")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="given together"):
        GroupSpec([I2], [I1], state_matrices=[I2])
    with pytest.raises(ValueError, match="unknown simulator"):
        GroupSpec([I2], [I1], state_matrices=[I2], simulator="bullet")
    with pytest.raises(ValueError, match="simulator-state matrix of element 1 is not orthogonal"):
        GroupSpec([I2, -I2], [I1, -I1], state_matrices=[I2, 2 * I2], simulator="classic")
    with pytest.raises(ValueError, match="not orthogonal"):
        GroupSpec.from_generators([2 * I2], [I1])
    with pytest.raises(ValueError, match="differing generator counts"):
        GroupSpec.from_generators([FLIP_Y, ROT90], [-I1])
    with pytest.raises(ValueError, match="no observation matrices"):
        GroupSpec([], [])


# ----------------------------------------------------------------------------- check_spaces
@pytest.fixture
def mirror_discrete() -> GroupSpec:
    return GroupSpec([I4, -I4], [I2, SWAP], action_type="discrete", name="mirror")


@pytest.fixture
def mirror_box() -> GroupSpec:
    return GroupSpec([I4, -I4], [I1, -I1], action_type="box", name="mirror")


def test_check_spaces_accepts(mirror_discrete, mirror_box):
    obs_space = spaces.Box(-np.inf, np.inf, (4,))
    mirror_discrete.check_spaces(obs_space, spaces.Discrete(2))
    mirror_box.check_spaces(obs_space, spaces.Box(-3.0, 3.0, (1,)))


@pytest.mark.parametrize(
    "obs_space, discrete_action, box_action, match",
    [
        (spaces.Box(-1, 1, (5,)), spaces.Discrete(2), spaces.Box(-1, 1, (1,)), "4-dimensional observations"),
        (spaces.Box(-1, 1, (2, 2)), spaces.Discrete(2), spaces.Box(-1, 1, (1,)), "flat Box observation space"),
        (spaces.Discrete(4), spaces.Discrete(2), spaces.Box(-1, 1, (1,)), "flat Box observation space"),
    ],
)
def test_check_spaces_rejects_observations(mirror_discrete, mirror_box, obs_space, discrete_action, box_action, match):
    with pytest.raises(ValueError, match=match):
        mirror_discrete.check_spaces(obs_space, discrete_action)
    with pytest.raises(ValueError, match=match):
        mirror_box.check_spaces(obs_space, box_action)


def test_check_spaces_rejects_actions(mirror_discrete, mirror_box):
    obs_space = spaces.Box(-1, 1, (4,))
    with pytest.raises(ValueError, match="permutes 2 actions"):
        mirror_discrete.check_spaces(obs_space, spaces.Discrete(3))
    with pytest.raises(ValueError, match="built for Discrete actions"):
        mirror_discrete.check_spaces(obs_space, spaces.Box(-1, 1, (2,)))
    with pytest.raises(ValueError, match="built for flat Box actions"):
        mirror_box.check_spaces(obs_space, spaces.Discrete(2))
    with pytest.raises(ValueError, match="1-dimensional actions"):
        mirror_box.check_spaces(obs_space, spaces.Box(-1, 1, (2,)))
    with pytest.raises(ValueError, match="does not map the action bounds"):
        mirror_box.check_spaces(obs_space, spaces.Box(low=np.zeros(1, np.float32), high=np.ones(1, np.float32)))


# ----------------------------------------------------------------------------- from_generators and representations
def test_d4_elements(d4):
    assert d4.order == 8
    assert d4.obs_dim == 2 and d4.action_dim == 2
    np.testing.assert_array_equal(d4.obs.matrices[0], I2)
    np.testing.assert_array_equal(d4.action.matrices[0], I2)
    # Latin square: every row and column of the table is a permutation of the elements
    for k in range(8):
        assert sorted(d4.table[k]) == list(range(8))
        assert sorted(d4.table[:, k]) == list(range(8))
    assert np.all(d4.table[0] == np.arange(8)) and np.all(d4.table[:, 0] == np.arange(8))
    # The table describes the matrices: F_h F_g = F_{hg}
    for h in range(8):
        for g in range(8):
            np.testing.assert_allclose(d4.obs.matrices[h] @ d4.obs.matrices[g], d4.obs.matrices[d4.table[h, g]], atol=1e-12)
            np.testing.assert_allclose(
                d4.action.matrices[h] @ d4.action.matrices[g], d4.action.matrices[d4.table[h, g]], atol=1e-12
            )


def test_regular_representation(d4):
    regular = d4.regular
    assert regular.order == 8 and regular.dim == 8
    eye = np.eye(8)
    for h in range(8):
        assert np.all(regular.matrices[h].sum(axis=0) == 1) and np.all(regular.matrices[h].sum(axis=1) == 1)
        for g in range(8):
            hg = d4.table[h, g]
            np.testing.assert_array_equal(regular.matrices[h] @ regular.matrices[g], regular.matrices[hg])
            np.testing.assert_array_equal(regular.matrices[h] @ eye[g], eye[hg])
    np.testing.assert_array_equal(regular.character(), [8] + [0] * 7)


def test_inverse(d4):
    for g in range(8):
        inv = d4.inverse[g]
        assert d4.table[g, inv] == 0 and d4.table[inv, g] == 0
        np.testing.assert_allclose(d4.obs.matrices[g] @ d4.obs.matrices[inv], I2, atol=1e-12)
    # Rotations by 90 and 270 degrees are each other's inverse, the reflections are their own
    rot90 = next(g for g in range(8) if np.allclose(d4.obs.matrices[g], ROT90))
    rot270 = next(g for g in range(8) if np.allclose(d4.obs.matrices[g], ROT90.T))
    flip = next(g for g in range(8) if np.allclose(d4.obs.matrices[g], FLIP_Y))
    assert d4.inverse[rot90] == rot270 and d4.inverse[flip] == flip


def test_abs_action(d4):
    abs_action = d4.abs_action
    np.testing.assert_array_equal(abs_action.matrices, np.abs(d4.action.matrices))
    # |G| of signed permutations is again a representation with the same table
    for h in range(8):
        for g in range(8):
            np.testing.assert_array_equal(abs_action.matrices[h] @ abs_action.matrices[g], abs_action.matrices[d4.table[h, g]])
    rotated = Representation(np.stack([I2, rotation(0.3)]), np.array([[0, 1], [1, 0]]), "rotated")
    with pytest.raises(ValueError, match="signed permutation"):
        rotated.abs()


def test_transform_box(d4):
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(5, 2)).astype(np.float32)
    actions = rng.normal(size=(5, 2)).astype(np.float32)
    for g in range(8):
        out = d4.transform_obs(g, obs)
        assert out.dtype == np.float32 and out.shape == (5, 2)
        np.testing.assert_allclose(out, obs @ d4.obs.matrices[g].T, rtol=1e-6)
        np.testing.assert_allclose(d4.transform_action(g, actions), actions @ d4.action.matrices[g].T, rtol=1e-6)
        # A single vector too
        np.testing.assert_allclose(d4.transform_obs(g, obs[0]), d4.obs.matrices[g] @ obs[0], rtol=1e-6)
    rot90 = next(g for g in range(8) if np.allclose(d4.obs.matrices[g], ROT90))
    np.testing.assert_allclose(d4.transform_obs(rot90, np.array([1.0, 0.0])), [0.0, 1.0])


def test_signed_permutations_are_applied_exactly_as_their_matrix_product_and_others_by_it():
    """Ant's mirror (a 105 x 105 signed permutation) and Reacher's C8 (rotations) give what their matrices give."""
    rng = np.random.default_rng(0)
    for name in ("Ant-v5", "Reacher-v5/C8"):
        spec = get_group(name)
        assert spec.obs.is_signed_permutation() == (name == "Ant-v5")
        for dtype in (np.float32, np.float64):
            obs = rng.normal(size=(3, 4, spec.obs_dim)).astype(dtype)
            actions = rng.normal(size=(7, spec.action_dim)).astype(dtype)
            for g in range(spec.order):
                product = (obs.astype(np.float64) @ spec.obs.matrices[g].T).astype(dtype)
                out = spec.transform_obs(g, obs)
                assert out.dtype == dtype and out.shape == obs.shape
                if name == "Ant-v5":
                    np.testing.assert_array_equal(out, product)
                else:
                    np.testing.assert_allclose(out, product, rtol=1e-6, atol=1e-6)
                expected = (actions.astype(np.float64) @ spec.action.matrices[g].T).astype(dtype)
                np.testing.assert_array_equal(spec.transform_action(g, actions), expected)


def test_transform_discrete():
    cycle = np.roll(np.eye(3), 1, axis=0)  # e_a -> e_{a+1}
    c3 = GroupSpec.from_generators([rotation(2 * np.pi / 3)], [cycle], action_type="discrete", name="C3")
    assert c3.order == 3
    perms = c3.action_permutations()
    eye = np.eye(3)
    for g in range(3):
        # The permutation acts on one-hot actions as the matrix does
        for a in range(3):
            np.testing.assert_array_equal(c3.action.matrices[g] @ eye[a], eye[perms[g, a]])
        # Composition follows the table
        for h in range(3):
            np.testing.assert_array_equal(perms[h][perms[g]], perms[c3.table[h, g]])
    np.testing.assert_array_equal(c3.transform_action(1, np.array([0, 1, 2, 2])), [1, 2, 0, 0])
    np.testing.assert_array_equal(c3.transform_action(2, np.array([0, 1, 2])), [2, 0, 1])
    assert int(c3.transform_action(1, np.int64(2))) == 0

    cartpole = get_group("CartPole-v1")
    np.testing.assert_array_equal(cartpole.transform_action(1, np.array([0, 1, 1])), [1, 0, 0])
    np.testing.assert_array_equal(cartpole.transform_action(0, np.array([0, 1, 1])), [0, 1, 1])


def test_trivial_group_and_representation_helpers(d4):
    trivial = GroupSpec.trivial_group(obs_dim=3, action_dim=2, action_type="discrete")
    assert trivial.order == 1 and trivial.obs_dim == 3 and trivial.action_dim == 2
    np.testing.assert_array_equal(trivial.table, [[0]])
    total = d4.obs.direct_sum(d4.action)
    assert total.dim == 4 and total.order == 8
    np.testing.assert_array_equal(total.matrices[:, :2, :2], d4.obs.matrices)
    np.testing.assert_array_equal(total.matrices[:, 2:, 2:], d4.action.matrices)
    np.testing.assert_array_equal(total.matrices[:, :2, 2:], 0.0)
    np.testing.assert_array_equal(d4.trivial.matrices, np.ones((8, 1, 1)))
    with pytest.raises(ValueError, match="order 8 and 1"):
        d4.obs.direct_sum(trivial.obs)
    assert d4.obs.key != d4.regular.key
    assert "order=8" in repr(d4)


# ----------------------------------------------------------------------------- registry
def test_builtins_registered():
    names = list_groups()
    assert names == sorted(names)
    for name in ("CartPole-v1", "InvertedPendulum-v4", "InvertedPendulum-v5"):
        assert name in names
        assert get_group(name).name == name
        assert get_group(name).order == 2


def test_get_group_unknown():
    with pytest.raises(KeyError, match="no symmetry group is registered for 'NoSuchEnv-v0'") as info:
        get_group("NoSuchEnv-v0")
    message = str(info.value)
    assert "CartPole-v1" in message and "InvertedPendulum-v5" in message
    assert "register_group('NoSuchEnv-v0', spec)" in message
    assert "policy_kwargs=dict(group=spec)" in message


@pytest.mark.usefixtures("clean_registry")
def test_register_group(mirror_box):
    register_group("Mirror-v0", mirror_box)
    assert get_group("Mirror-v0") is mirror_box
    assert "Mirror-v0" in list_groups()
    other = GroupSpec([I4, -I4], [I1, -I1], name="other")
    with pytest.raises(ValueError, match=r"already registered as 'Mirror-v0'.*overwrite=True"):
        register_group("Mirror-v0", other)
    assert get_group("Mirror-v0") is mirror_box
    register_group("Mirror-v0", other, overwrite=True)
    assert get_group("Mirror-v0") is other
    with pytest.raises(ValueError, match="already registered"):
        register_group("CartPole-v1", other)
    with pytest.raises(TypeError, match="needs a GroupSpec"):
        register_group("Bad-v0", "CartPole-v1")  # type: ignore[arg-type]


def test_registry_cleaned_up():
    # Runs after test_register_group: the fixture removed its entries
    assert "Mirror-v0" not in list_groups()
    assert get_group("CartPole-v1").name == "CartPole-v1"


def test_resolve_group(mirror_box):
    assert resolve_group(mirror_box) is mirror_box
    assert resolve_group("CartPole-v1") is get_group("CartPole-v1")
    with pytest.raises(TypeError, match="registry name, a GroupSpec or a group record"):
        resolve_group(3)  # type: ignore[arg-type]
    record = get_group("CartPole-v1").to_record()
    assert resolve_group(record) is get_group("CartPole-v1")  # the registered group, with its simulator matrices
    assert GroupSpec.from_record(record).same_matrices(get_group("CartPole-v1"))
    with pytest.raises(ValueError, match="a group record needs action, obs"):
        resolve_group({"name": "x", "action_type": "box"})
    with pytest.raises(KeyError):
        resolve_group("NoSuchEnv-v0")


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.parametrize("env_id", ["CartPole-v1", "InvertedPendulum-v4", "InvertedPendulum-v5"])
def test_builtins_fit_real_envs(env_id):
    env = gym.make(env_id)
    try:
        spec = get_group(env_id)
        spec.check_spaces(env.observation_space, env.action_space)
        assert spec.state is not None and spec.simulator is not None
    finally:
        env.close()


def test_register_group_needs_a_name():
    with pytest.raises(TypeError, match="non-empty string"):
        register_group(123, get_group("CartPole-v1"))
    with pytest.raises(TypeError, match="non-empty string"):
        register_group("", get_group("CartPole-v1"))

"""
The equivariant layers: exact at random weights for every assembly path, the trivial group as a plain MLP, the
initial variance, the assembled-weight cache and its invalidation, and gradients through the assembly.
"""

import pickle

import numpy as np
import pytest
import torch as th
from groups_zoo import zoo

from sb3_equivariant.groups import GroupSpec
from sb3_equivariant.nn import (
    AffineSpec,
    EquivariantLinear,
    EquivariantMaps,
    EquivariantMLP,
    affine,
    equivariant_basis,
    set_weight_cache,
)

GROUPS = zoo()


@pytest.fixture(params=["shared", "own"])
def assembly(request, monkeypatch):
    """Both ways of gathering sparse weights: one gather for the network (small weights) or one per weight (large)."""
    if request.param == "own":
        monkeypatch.setattr(affine, "LARGE_WEIGHT", 0)
    return request.param


def max_equivariance_error(net, spec, rep_in, rep_out, x):
    out = net(x)
    worst = 0.0
    for f, g in zip(rep_in.matrices, rep_out.matrices):
        f, g = th.tensor(f, dtype=th.float32), th.tensor(g, dtype=th.float32)
        worst = max(worst, (net(x @ f.T) - out @ g.T).abs().max().item())
    return worst, out.abs().max().item()


@pytest.mark.parametrize("name", GROUPS)
@pytest.mark.parametrize("activation", [th.nn.ReLU, th.nn.Tanh, th.nn.GELU])
def test_mlp_exactly_equivariant_at_random_weights(name, activation, assembly):
    spec = GROUPS[name]
    th.manual_seed(0)
    units = 8 * spec.order
    for rep_out in (spec.action, spec.trivial, spec.regular):
        net = EquivariantMLP(spec.obs, [units, units], rep_out, activation, hidden_gain=1.4, output_gain=1.0)
        with th.no_grad():  # random non-zero biases too
            for i in range(len(net.layers)):
                bias = net.layer_coefficients(i)[1]
                if bias is not None:
                    bias.normal_()
        x = 3 * th.randn(256, spec.obs_dim)
        err, scale = max_equivariance_error(net, spec, spec.obs, rep_out, x)
        assert err <= 1e-5 * (1 + scale), (name, rep_out.name, err)
        assert scale > 1e-3  # the network is not trivially zero


def test_trivial_group_gives_plain_mlp():
    spec = GroupSpec.trivial_group(5, 3)
    th.manual_seed(0)
    plain = th.nn.Sequential(th.nn.Linear(5, 16), th.nn.Tanh(), th.nn.Linear(16, 3))
    equiv = EquivariantMLP(spec.obs, [16], spec.action, th.nn.Tanh)
    assert equiv.coefficients.numel() == sum(p.numel() for p in plain.parameters())  # one parameter per weight entry
    with th.no_grad():
        for i, linear in enumerate([plain[0], plain[2]]):
            # the basis is the standard one: coefficients are the weight entries, block by block
            weight, bias = equiv.layer_coefficients(i)
            c_out, c_in, _ = weight.shape
            d_out, d_in = equiv.layers[i].rep_out.dim, equiv.layers[i].rep_in.dim
            blocks = linear.weight.reshape(c_out, d_out, c_in, d_in).permute(0, 2, 1, 3)
            weight.copy_(blocks.reshape(c_out, c_in, d_out * d_in))
            bias.copy_(linear.bias.reshape(bias.shape))
    x = th.randn(32, 5)
    th.testing.assert_close(equiv(x), plain(x), rtol=0, atol=1e-6)


def test_fast_path_matches_dense_einsum(assembly):
    for spec in GROUPS.values():
        net = EquivariantMLP(spec.obs, [2 * spec.order, 3 * spec.order], spec.action)
        for fast, dense in zip(net.assemble(), net.assemble_dense()):
            for a, b in zip(fast, dense):
                th.testing.assert_close(a, b, rtol=0, atol=0)


def scaled_basis(rep_in, rep_out) -> th.Tensor:
    """The orthonormal basis, scaled to largest entries of 1 where its elements have disjoint supports (orbit sums)."""
    basis = th.tensor(equivariant_basis(rep_in, rep_out), dtype=th.float32)
    if len(basis) and ((basis != 0).sum(0) <= 1).all():
        basis = basis / basis.abs().amax(dim=(1, 2), keepdim=True)
    return basis


def test_dense_assembly_is_the_sum_over_the_basis():
    for spec in (GROUPS["C8-rotation-obs"], GROUPS["D4-plane"]):
        net = EquivariantMLP(spec.obs, [2 * spec.order], spec.action)
        for i, (weight, bias) in enumerate(net.assemble_dense()):
            layer = net.layers[i]
            theta, theta_bias = net.layer_coefficients(i)
            expected = th.einsum("oik,kab->oaib", theta, scaled_basis(layer.rep_in, layer.rep_out))
            th.testing.assert_close(weight, expected.reshape(weight.shape))
            if theta_bias is None:  # no invariant vector in the output: no bias
                assert bias is None and len(equivariant_basis(layer.rep_out.trivial(), layer.rep_out)) == 0
                continue
            expected = th.einsum("oik,kab->oaib", theta_bias, scaled_basis(layer.rep_out.trivial(), layer.rep_out))
            th.testing.assert_close(bias, expected.reshape(bias.shape))


def test_gather_path_used_for_signed_permutations_only():
    assert EquivariantMLP(GROUPS["D4-plane"].obs, [16], GROUPS["D4-plane"].action).layers[0].assembly == "shared"
    assert EquivariantMLP(GROUPS["C8-rotation-obs"].obs, [16], GROUPS["C8-rotation-obs"].action).layers[0].assembly == "dense"


def test_trivial_group_weights_are_the_coefficients():
    """With the trivial group there is nothing to gather: every weight is a view of the flat parameter, in order."""
    spec = GroupSpec.trivial_group(5, 3)
    net = EquivariantMLP(spec.obs, [8, 8], spec.action)
    assert net.plain
    flat = th.cat([t.reshape(-1) for weight, bias in net.assemble() for t in (weight, bias)])
    th.testing.assert_close(flat, net.coefficients, rtol=0, atol=0)
    assert net.assemble()[0][0].data_ptr() == net.coefficients.data_ptr()


def test_maps_share_one_parameter_and_stay_equivariant():
    spec = GROUPS["D4-plane"]
    maps = EquivariantMaps([AffineSpec(spec.obs, spec.regular, 1, 3), AffineSpec(spec.regular, spec.action, 3, 2, bias=False)])
    assert [name for name, _ in maps.named_parameters()] == ["coefficients"]
    (w0, b0), (w1, b1) = maps.assemble()
    assert b1 is None and w0.shape == (3 * spec.order, spec.obs_dim) and w1.shape == (2 * spec.action_dim, 3 * spec.order)
    for g in range(spec.order):
        reg = np.kron(np.eye(3), spec.regular.matrices[g])
        np.testing.assert_allclose(w0.detach().numpy() @ spec.obs.matrices[g], reg @ w0.detach().numpy(), atol=1e-6)
        np.testing.assert_allclose(reg @ b0.detach().numpy(), b0.detach().numpy(), atol=1e-6)
        act = np.kron(np.eye(2), spec.action.matrices[g])
        np.testing.assert_allclose(w1.detach().numpy() @ reg, act @ w1.detach().numpy(), atol=1e-6)


@pytest.mark.parametrize("gain", [None, 1.0, np.sqrt(2)])
def test_init_variance_matches_plain_layer(gain):
    spec = GROUPS["D4-plane"]
    th.manual_seed(0)
    layer = EquivariantLinear(spec.regular, spec.regular, 64, 32, gain=gain)  # 512 -> 256 units
    weight, bias = layer.weight_and_bias()
    fan_in, fan_out = 512, 256
    expected = 1 / (3 * fan_in) if gain is None else gain**2 / max(fan_in, fan_out)
    assert weight.var().item() == pytest.approx(expected, rel=0.1)
    if gain is None:
        assert bias.var().item() == pytest.approx(1 / (3 * fan_in), rel=0.5)
    else:
        assert bias.abs().max().item() == 0.0


def dense(net):
    return net.assemble_dense()[0][0]


def test_weight_cache_is_reused_and_invalidated():
    spec = GROUPS["D4-plane"]
    layer = EquivariantLinear(spec.regular, spec.regular, 4, 4, gain=1.0)
    x = th.randn(8, 32)
    with th.no_grad():
        w1, _ = layer.weight_and_bias()
        w2, _ = layer.weight_and_bias()
    assert w1 is w2  # no coefficient changed: the cached weight is served

    optimizer = th.optim.Adam(layer.parameters(), lr=0.1)
    layer(x).square().sum().backward()
    optimizer.step()
    with th.no_grad():
        w3, _ = layer.weight_and_bias()
        th.testing.assert_close(w3, dense(layer), rtol=0, atol=0)
    assert not th.equal(w3, w1)

    with th.no_grad():
        layer.coefficients.mul_(2.0)  # in-place update bumps the version counter
        th.testing.assert_close(layer.weight_and_bias()[0], 2 * w3, rtol=0, atol=1e-7)

    layer.load_state_dict({k: v + 1.0 for k, v in layer.state_dict().items()})
    with th.no_grad():
        th.testing.assert_close(layer.weight_and_bias()[0], dense(layer), rtol=0, atol=0)

    layer.double()  # conversions replace the tensors: the cache goes too
    with th.no_grad():
        assert layer.weight_and_bias()[0].dtype == th.float64


def test_the_cache_sees_writes_that_bypass_the_version_counter():
    spec = GROUPS["C2-signflip"]
    layer = EquivariantLinear(spec.regular, spec.regular, 4, 4, gain=1.0)
    with th.no_grad():
        before = layer.weight_and_bias()[0].clone()
    layer.coefficients.data.mul_(3.0)  # what SB3's polyak_update does
    with th.no_grad():
        th.testing.assert_close(layer.weight_and_bias()[0], 3 * before, rtol=0, atol=1e-6)
    kept = layer.coefficients.data  # a .data taken before a call and written after it
    with th.no_grad():
        layer.weight_and_bias()
    kept.mul_(0.5)
    with th.no_grad():
        th.testing.assert_close(layer.weight_and_bias()[0], 1.5 * before, rtol=0, atol=1e-6)
    layer.coefficients.data = th.zeros_like(layer.coefficients)  # a replaced tensor
    with th.no_grad():
        assert not layer.weight_and_bias()[0].any()
    memory = np.ones(layer.coefficients.numel(), dtype=np.float32)
    for value in (2.0, 4.0):  # load_from_vector twice from one array written in between: the same address each time
        memory[:] = value
        th.nn.utils.vector_to_parameters(th.as_tensor(memory), [layer.coefficients])
        with th.no_grad():
            th.testing.assert_close(layer.weight_and_bias()[0], dense(layer), rtol=0, atol=0)
            assert layer.weight_and_bias()[0].abs().max().item() == value
    set_weight_cache(layer, False)
    with th.no_grad():
        th.testing.assert_close(layer.weight_and_bias()[0], dense(layer), rtol=0, atol=0)


WIDE_WRITES = {
    "optimiser step": lambda net, new: _step(net),
    "load_state_dict": lambda net, new: net.load_state_dict({"coefficients": new}),
    "data.copy_": lambda net, new: net.coefficients.data.copy_(new),
    "data =": lambda net, new: setattr(net.coefficients, "data", new),
    "vector_to_parameters": lambda net, new: th.nn.utils.vector_to_parameters(new, net.parameters()),
}


def _step(net) -> None:
    optimizer = th.optim.Adam(net.parameters(), lr=0.1)
    net(th.randn(4, net.in_features)).square().sum().backward()
    optimizer.step()


@pytest.mark.parametrize("write", list(WIDE_WRITES))
def test_wide_networks_cache_follows_every_write(write):
    """At 1024 units (layers with gathers of their own), every write path reaches the cached weights."""
    spec = GROUPS["C2-signflip"]
    net = EquivariantMLP(spec.obs, [1024, 1024], spec.action)
    assert "own" in [layer.assembly for layer in net.layers]
    x = th.randn(3, net.in_features)
    with th.no_grad():
        before = net(x)  # fills the cache
    WIDE_WRITES[write](net, th.randn_like(net.coefficients))
    with th.no_grad():
        after = net(x)
        expected = x
        for i, (weight, bias) in enumerate(net.assemble_dense()):
            expected = th.nn.functional.linear(expected, weight, bias)
            expected = net.activation(expected) if i < net.n_activations else expected
    assert not th.equal(after, before)
    th.testing.assert_close(after, expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("replace", ["assign", "pickle"])
def test_coefficients_of_another_kind_are_never_cached(replace):
    spec = GROUPS["C2-signflip"]
    layer = EquivariantLinear(spec.regular, spec.regular, 4, 4, gain=1.0)
    if replace == "assign":  # load_state_dict(assign=True) sets a plain nn.Parameter
        layer.load_state_dict({k: v.clone() for k, v in layer.state_dict().items()}, assign=True)
    else:  # unpickling gives torch's own Parameter back
        layer = pickle.loads(pickle.dumps(layer))
    assert type(layer.coefficients) is th.nn.Parameter
    with th.no_grad():
        layer.weight_and_bias()
        layer.coefficients.data.mul_(2.0)  # a plain parameter's .data write leaves no trace: nothing may be cached
        th.testing.assert_close(layer.weight_and_bias()[0], dense(layer), rtol=0, atol=0)


def test_cache_not_in_state_dict():
    spec = GROUPS["C4-rotation"]
    net = EquivariantMLP(spec.obs, [8], spec.action)
    with th.no_grad():
        net(th.randn(2, 2))
    assert list(net.state_dict()) == ["coefficients"]


def test_gradients_flow_through_assembly(assembly):
    spec = GROUPS["C3-cycle"]
    net = EquivariantMLP(spec.obs, [6], spec.action)
    net(th.randn(4, 3)).sum().backward()
    for i in range(len(net.layers)):
        weight, _ = net._layer_coefficients(net.coefficients.grad, i)
        assert weight.abs().sum() > 0  # every layer receives gradient


def test_hidden_units_must_divide():
    spec = GROUPS["D4-plane"]
    with pytest.raises(ValueError, match="not a positive multiple of the group order 8"):
        EquivariantMLP(spec.obs, [63], spec.action)


@pytest.mark.parametrize("name", ["C2-signflip", "C3-cycle", "D4-plane", "C8-rotation-obs"])
def test_a_gradient_pass_computes_what_the_assembled_weights_do(name, monkeypatch):
    """Maps into the regular representation as one product with the gathered input: the same outputs and gradients."""
    monkeypatch.setattr(affine, "LARGE_WEIGHT", 0)  # every sparse weight large: its own gather, stacked where it can
    spec = GROUPS[name]
    th.manual_seed(0)
    net = EquivariantMLP(spec.obs, [4 * spec.order, 4 * spec.order], spec.action, th.nn.Tanh)
    # the hidden layers (C8's first is a product with its dense basis)
    assert [layer.stacked for layer in net.layers][:2] == [name != "C8-rotation-obs", True]
    x = th.randn(5, 7, spec.obs_dim)  # leading dimensions are kept
    out = net(x)
    weights = net.assemble()
    expected = x
    for i, (weight, bias) in enumerate(weights):
        expected = th.nn.functional.linear(expected, weight, bias)
        expected = th.tanh(expected) if i < 2 else expected
    th.testing.assert_close(out, expected, rtol=1e-6, atol=1e-6)
    (grad,) = th.autograd.grad(out.square().sum(), net.coefficients)
    (expected_grad,) = th.autograd.grad(expected.square().sum(), net.coefficients)
    th.testing.assert_close(grad, expected_grad, rtol=1e-5, atol=1e-6)
    with th.no_grad():  # the cached weights
        th.testing.assert_close(net(x), out.detach(), rtol=1e-6, atol=1e-6)


def test_large_weights_are_gathered_with_small_indices():
    """A wide layer's gather index has the size of one output channel's rows, not of the weight."""
    spec = GROUPS["D4-plane"]
    net = EquivariantMLP(spec.obs, [1024, 1024], spec.action)
    assert [layer.assembly for layer in net.layers] == ["shared", "own", "shared"]
    assert [layer.stacked for layer in net.layers] == [False, True, False]
    rows, cols = net.layers[1].shape
    assert net.get_buffer("layer1_weight_index").numel() == cols * spec.order  # 1024 x 8, for 1024 x 1024 weight entries
    assert net.shared_index.numel() < rows * cols
    for fast, dense in zip(net.assemble(), net.assemble_dense()):
        for a, b in zip(fast, dense):
            th.testing.assert_close(a, b, rtol=0, atol=0)

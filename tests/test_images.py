"""Image groups and EquivCnnPolicy: g moves pixels, channels and actions; the networks follow exactly."""

import subprocess
import sys

import gymnasium as gym
import minigrid  # noqa: F401  (registers the MiniGrid envs)
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from minigrid.wrappers import ImgObsWrapper
from processes import cli, one_line_exit_2
from sb3_contrib import QRDQN
from stable_baselines3 import A2C, DQN, PPO, SAC, TD3
from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack, VecTransposeImage
from torch import nn

import sb3_equivariant  # noqa: F401  (registers the policy names)
from sb3_equivariant.export import export_actor
from sb3_equivariant.groups import ImageGroupSpec, check_symmetry, get_group
from sb3_equivariant.groups.image import grid_source
from sb3_equivariant.groups.minigrid import minigrid_mirror
from sb3_equivariant.nn.conv import Conv, EquivariantCNN, EquivariantConv2d, MaxPool
from sb3_equivariant.policies.cnn_features import NATURE_LAYERS, SMALL_GRID_LAYERS, trivial_image_group

FLIP_0, FLIP_1, TURN = np.diag([-1.0, 1.0]), np.diag([1.0, -1.0]), np.array([[0.0, -1.0], [1.0, 0.0]])
SWAP = np.eye(3)[[1, 0, 2]]  # channels 0 and 1 exchanged
SIGNED_SWAP = SWAP * [[-1.0], [-1.0], [1.0]]  # exchanged and negated (float images)
GROUPS = {
    "flip axis 0": [FLIP_0],
    "flip axis 1": [FLIP_1],
    "C4": [TURN],
    "D4": [FLIP_0, TURN],
}


def image_group(name: str, channels: np.ndarray = SWAP, n_actions: int = 3) -> ImageGroupSpec:
    gens = GROUPS[name]
    actions = [np.eye(n_actions)[[1, 0, *range(2, n_actions)]]] + [np.eye(n_actions)] * (len(gens) - 1)
    return ImageGroupSpec.from_generators(gens, [channels] * len(gens), actions, name=name)


def test_grid_source_is_numpy_s_flips_and_quarter_turns():
    x = np.arange(12).reshape(3, 4)
    assert np.array_equal(x.flat[grid_source(FLIP_0, (3, 4))].reshape(3, 4), x[::-1])
    assert np.array_equal(x.flat[grid_source(FLIP_1, (3, 4))].reshape(3, 4), x[:, ::-1])
    y = np.arange(16).reshape(4, 4)
    assert np.array_equal(y.flat[grid_source(TURN, (4, 4))].reshape(4, 4), np.rot90(y))
    with pytest.raises(ValueError, match="needs a square grid"):
        grid_source(TURN, (3, 4))


def test_transform_obs_in_either_layout_is_one_action_of_the_group():
    spec = image_group("D4")
    assert spec.order == 8
    hwc = np.random.default_rng(0).integers(0, 255, (5, 6, 6, 3)).astype(np.uint8)
    chw = hwc.transpose(0, 3, 1, 2)
    for g in range(spec.order):
        moved = spec.transform_obs(g, hwc)
        assert moved.dtype == np.uint8
        assert np.array_equal(spec.transform_obs(g, chw), moved.transpose(0, 3, 1, 2))
        for h in range(spec.order):  # a representation: g (h x) = (g h) x
            assert np.array_equal(spec.transform_obs(g, spec.transform_obs(h, hwc)), spec.transform_obs(spec.table[g, h], hwc))


def test_a_bad_image_group_or_space_is_refused_with_its_reason():
    with pytest.raises(ValueError, match="not a signed permutation"):
        ImageGroupSpec([np.eye(2), np.array([[0.6, 0.8], [-0.8, 0.6]])], [np.eye(3)] * 2, [np.eye(3)] * 2)
    with pytest.raises(ValueError, match="differing element counts"):
        ImageGroupSpec([np.eye(2), FLIP_0], [np.eye(3)], [np.eye(3)] * 2)
    with pytest.raises(ValueError, match="not closed"):
        ImageGroupSpec([np.eye(2), TURN], [np.eye(3)] * 2, [np.eye(3)] * 2)
    c4 = image_group("C4")
    with pytest.raises(ValueError, match="needs square images, but they are 6 x 8"):
        c4.check_spaces(spaces.Box(0, 255, (6, 8, 3), np.uint8), spaces.Discrete(3))
    with pytest.raises(ValueError, match="acts on images with 3 channels"):
        c4.check_spaces(spaces.Box(0, 255, (6, 6, 4), np.uint8), spaces.Discrete(3))
    with pytest.raises(ValueError, match="wrap the env so that it gives the image alone"):
        c4.check_spaces(spaces.Dict({"image": spaces.Box(0, 255, (6, 6, 3), np.uint8)}), spaces.Discrete(3))
    signed = image_group("flip axis 0", channels=np.diag([-1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="cannot be negated"):
        signed.check_spaces(spaces.Box(0, 255, (6, 6, 3), np.uint8), spaces.Discrete(3))
    signed.check_spaces(spaces.Box(-1, 1, (6, 6, 3), np.float32), spaces.Discrete(3))
    with pytest.raises(ValueError, match="permutes 3 actions"):
        c4.check_spaces(spaces.Box(0, 255, (6, 6, 3), np.uint8), spaces.Discrete(4))


def test_an_image_group_record_gives_the_same_group():
    spec = image_group("D4")
    again = ImageGroupSpec.from_record(spec.to_record())
    assert again.same_matrices(spec) and not again.same_matrices(image_group("C4"))


@pytest.mark.parametrize("name", list(GROUPS))
@pytest.mark.parametrize(
    "shape, layers, features, channels",
    [
        ((3, 7, 7), SMALL_GRID_LAYERS, 128, SWAP),
        ((3, 84, 84), NATURE_LAYERS, 512, SWAP),
        ((3, 9, 9), [Conv(16, 3, 2, 1)], 32, SWAP),
        ((3, 7, 7), SMALL_GRID_LAYERS, 128, SIGNED_SWAP),
    ],
    ids=["minigrid", "nature", "padded", "signed channels"],
)
def test_the_cnn_is_exactly_equivariant_at_random_weights(name, shape, layers, features, channels):
    spec = image_group(name, channels)
    net = EquivariantCNN(spec.grid.matrices, spec.channels, shape, layers, features).double()
    x = np.random.default_rng(1).normal(size=(4, *shape))
    with th.no_grad():
        y = net(th.as_tensor(x)).numpy()
        out = spec.channels.regular().copies(features // spec.order)
        for g in range(spec.order):
            moved = net(th.as_tensor(spec.transform_obs(g, x))).numpy()
            assert np.abs(moved - out.apply(g, y)).max() < 1e-10 * (1 + np.abs(y).max())
    assert np.abs(y).max() > 0


def test_with_the_trivial_group_the_convolution_is_nn_conv2d():
    grid, rep = trivial_image_group(3)
    conv = EquivariantConv2d(grid, rep, 8, 3, stride=2, padding=1)
    plain = nn.Conv2d(3, 8, 3, stride=2, padding=1)
    plain.load_state_dict(conv.state_dict())
    x = th.randn(2, 3, 9, 9)
    assert not conv.tied and th.equal(conv(x), plain(x))
    whole = EquivariantConv2d(grid, rep, 8, 9)  # a window over the whole map: run as Flatten and Linear
    plain = nn.Conv2d(3, 8, 9)
    plain.load_state_dict(whole.state_dict())
    assert whole(x).shape == (2, 8, 1, 1) and th.allclose(whole(x), plain(x), atol=1e-6)


def test_the_cached_tied_kernel_follows_every_write_of_the_free_one():
    spec = image_group("D4")
    conv = EquivariantConv2d(spec.grid.matrices, spec.channels, 16, 3)
    x = th.randn(2, 3, 7, 7)

    def check() -> None:
        with th.no_grad():
            cached = conv(x)
        assert th.equal(cached, th.nn.functional.conv2d(x, conv._tied(), conv.bias.repeat_interleave(8)))

    check()
    conv.weight.data.mul_(2.0)  # a .data write, as SB3's polyak_update makes
    check()
    conv.bias.data.add_(1.0)  # the bias is tied and cached too
    check()
    conv.weight.data = th.randn_like(conv.weight)  # .data replaced, as vector_to_parameters does
    check()
    conv.load_state_dict({"weight": th.randn_like(conv.weight), "bias": conv.bias.detach()})
    check()
    optimizer = th.optim.SGD(conv.parameters(), lr=0.1)
    conv.weight.grad, conv.bias.grad = th.randn_like(conv.weight), th.zeros_like(conv.bias)
    optimizer.step()  # the cache was filled by the last check
    check()
    conv.weight = nn.Parameter(th.randn_like(conv.weight))  # a plain parameter in its place: no cache, still right
    check()


def test_the_tied_kernel_has_one_free_entry_per_group_orbit():
    spec = image_group("D4")
    conv = EquivariantConv2d(spec.grid.matrices, spec.channels, 16, 3)
    assert conv.weight.shape == (2, 3, 3, 3) and conv.full_weight().shape == (16, 3, 3, 3)
    assert sum(p.numel() for p in conv.parameters()) == 2 * 27 + 2
    # each element's moved copy reads every free entry once
    assert th.equal(th.bincount(conv.index, minlength=27), th.full((27,), 8))
    tied = conv.full_weight().detach().view(2, 8, 3, 3, 3)
    for g in range(8):
        source = th.as_tensor(grid_source(spec.grid.matrices[g], (3, 3)))
        moved = conv.weight.detach().flatten(2)[:, :, source].view(2, 3, 3, 3)[:, spec.channels.signed_permutations()[0][g]]
        assert th.equal(tied[:, g], moved)


def test_a_window_that_leaves_pixels_unread_at_one_side_is_refused():
    spec = image_group("flip axis 1")
    with pytest.raises(ValueError, match=r"leaves 1 pixel\(s\) unread at one side"):
        EquivariantCNN(spec.grid.matrices, spec.channels, (3, 8, 8), [Conv(16, 3, 2)], 32)
    with pytest.raises(ValueError, match="max pooling"):
        EquivariantCNN(spec.grid.matrices, spec.channels, (3, 7, 7), [MaxPool(2)], 32)
    with pytest.raises(ValueError, match="not a positive multiple of the group order 2"):
        EquivariantCNN(spec.grid.matrices, spec.channels, (3, 7, 7), [Conv(15, 2)], 32)
    # the group moves axis 1 only: axis 0 may leave a row unread
    EquivariantCNN(spec.grid.matrices, spec.channels, (3, 8, 7), [Conv(16, 3, 2)], 32)


def test_a_minigrid_group_is_found_before_minigrid_is_imported():
    code = "from sb3_equivariant.groups import get_group; print(get_group('MiniGrid-DoorKey-5x5-v0').name)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "MiniGrid-DoorKey-5x5-v0"


def test_minigrid_s_mirror_is_a_symmetry_and_a_wrong_one_is_caught():
    assert check_symmetry("MiniGrid-DoorKey-5x5-v0", n_states=60).verdict == "exact"
    assert check_symmetry("MiniGrid-MemoryS7-v0", n_states=60).verdict == "exact"
    unswapped = ImageGroupSpec([np.eye(2), FLIP_0], [np.eye(3)] * 2, [np.eye(7)] * 2, simulator="minigrid", name="unswapped")
    report = check_symmetry("MiniGrid-DoorKey-5x5-v0", unswapped, n_states=60)
    assert report.verdict == "broken" and "next views differ" in report.reason
    stochastic = check_symmetry("MiniGrid-Dynamic-Obstacles-6x6-v0", minigrid_mirror(n_actions=3), n_states=60)
    assert stochastic.verdict == "broken"
    with pytest.raises(KeyError, match="obstacles move at random"):
        get_group("MiniGrid-Dynamic-Obstacles-6x6-v0")


def minigrid_env() -> gym.Env:
    return ImgObsWrapper(gym.make("MiniGrid-DoorKey-5x5-v0"))


def views(n: int = 16) -> np.ndarray:
    env = minigrid_env()
    out = [env.reset(seed=i)[0] for i in range(n)]
    return np.stack(out).transpose(0, 3, 1, 2)  # as the policy sees them, after VecTransposeImage


def assert_policy_exact(model, obs: np.ndarray) -> None:
    spec = model.policy.group_spec
    perm = spec.action_permutations()
    o = th.as_tensor(obs)
    with th.no_grad():
        for g in range(spec.order):
            og = th.as_tensor(spec.transform_obs(g, obs))
            if isinstance(model, DQN):
                for net in (model.policy.q_net, model.policy.q_net_target):
                    q, qg = net(o), net(og)
                    assert (qg[:, perm[g]] - q).abs().max() < 1e-5 * (1 + q.abs().max())
                continue
            logits = model.policy.get_distribution(o).distribution.logits
            moved = model.policy.get_distribution(og).distribution.logits
            assert (moved[:, perm[g]] - logits).abs().max() < 1e-5 * (1 + logits.abs().max())
            values, moved_values = model.policy.predict_values(o), model.policy.predict_values(og)
            assert (values - moved_values).abs().max() < 1e-5 * (1 + values.abs().max())


@pytest.mark.parametrize(
    "algo, kwargs",
    [
        (PPO, {"n_steps": 64, "batch_size": 32, "n_epochs": 2}),
        (A2C, {"n_steps": 8}),
        (DQN, {"learning_starts": 32, "train_freq": 1, "target_update_interval": 16, "buffer_size": 500}),
    ],
    ids=["PPO", "A2C", "DQN"],
)
def test_equiv_cnn_policy_is_exact_at_random_weights_after_learning_and_after_reload(algo, kwargs, tmp_path):
    model = algo("EquivCnnPolicy", minigrid_env(), seed=0, **kwargs)
    assert model.policy.group_spec.name == "MiniGrid-DoorKey-5x5-v0"
    obs = views()
    assert_policy_exact(model, obs)
    before = [p.clone() for p in model.policy.parameters()]
    model.learn(128)
    assert any(not th.equal(a, b) for a, b in zip(before, model.policy.parameters()))
    assert_policy_exact(model, obs)
    model.save(tmp_path / "model")
    loaded = algo.load(tmp_path / "model")
    assert_policy_exact(loaded, obs)
    actions, _ = loaded.predict(obs, deterministic=True)
    assert np.array_equal(actions, model.predict(obs, deterministic=True)[0])


@pytest.mark.parametrize("algo", [PPO, A2C, DQN], ids=["PPO", "A2C", "DQN"])
def test_cnn_policy_with_the_plain_extractor_is_the_same_network_without_the_group(algo):
    from sb3_equivariant.policies.cnn_features import EquivCnnExtractor

    def layers(policy):
        return [(m.in_channels, m.out_features, m.kernel_size) for m in policy.modules() if isinstance(m, EquivariantConv2d)]

    kwargs = {"buffer_size": 100} if algo is DQN else {}
    equivariant = algo("EquivCnnPolicy", minigrid_env(), **kwargs).policy
    plain = algo("CnnPolicy", minigrid_env(), policy_kwargs={"features_extractor_class": EquivCnnExtractor}, **kwargs).policy
    assert plain.net_arch == equivariant.net_arch and equivariant.net_arch in ([64, 64], {"pi": [64, 64], "vf": [64, 64]})
    assert layers(plain) == layers(equivariant)
    if algo is not DQN:
        assert (plain.mlp_extractor.latent_dim_pi, plain.mlp_extractor.latent_dim_vf) == (
            equivariant.mlp_extractor.latent_dim_pi,
            equivariant.mlp_extractor.latent_dim_vf,
        )


class Frames(gym.Env):
    """Random 84 x 84 RGB frames, for frame stacking."""

    observation_space = spaces.Box(0, 255, (84, 84, 3), np.uint8)
    action_space = spaces.Discrete(3)

    def _frame(self) -> np.ndarray:
        return self.np_random.integers(0, 256, self.observation_space.shape, dtype=np.uint8)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return self._frame(), {}

    def step(self, action):
        return self._frame(), 0.0, False, False, {}


def test_frame_stacked_84x84_frames_through_vec_transpose_image():
    spec = image_group("D4").stacked(4)
    venv = VecTransposeImage(VecFrameStack(DummyVecEnv([Frames]), 4))
    assert venv.observation_space.shape == (12, 84, 84)
    model = PPO("EquivCnnPolicy", venv, policy_kwargs={"group": spec}, n_steps=16, batch_size=16, n_epochs=1, seed=0)
    frames = np.random.default_rng(2).integers(0, 255, (4, 12, 84, 84)).astype(np.uint8)
    assert_policy_exact(model, frames)
    model.learn(16)
    assert_policy_exact(model, frames)


class Steering(gym.Env):
    """Small random frames with a 2-d Box action: a left-right flip of the frame negates the first action."""

    observation_space = spaces.Box(0, 255, (12, 12, 3), np.uint8)
    action_space = spaces.Box(-1, 1, (2,), np.float32)

    def _frame(self) -> np.ndarray:
        return self.np_random.integers(0, 256, self.observation_space.shape, dtype=np.uint8)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return self._frame(), {}

    def step(self, action):
        return self._frame(), float(action[1]), False, False, {}


STEERING = ImageGroupSpec([np.eye(2), FLIP_1], [np.eye(3)] * 2, [np.eye(2), np.diag([-1.0, 1.0])], "box", "steering")
SMALL_CNN = {"features_extractor_kwargs": {"layers": [[8, 3], [16, 2, 2]], "features_dim": 32}, "net_arch": [32]}


@pytest.mark.parametrize("algo", [SAC, TD3], ids=["SAC", "TD3"])
def test_off_policy_equiv_cnn_policies_have_an_equivariant_actor_and_invariant_critics(algo):
    model = algo(
        "EquivCnnPolicy", Steering(), policy_kwargs={"group": STEERING, **SMALL_CNN}, learning_starts=16, buffer_size=200
    )
    model.learn(48)
    obs = np.random.default_rng(3).integers(0, 255, (6, 3, 12, 12)).astype(np.uint8)
    flipped = STEERING.transform_obs(1, obs)
    actions = th.as_tensor(np.random.default_rng(4).uniform(-1, 1, (6, 2)), dtype=th.float32)
    sign = th.tensor([-1.0, 1.0])
    with th.no_grad():
        o, of = th.as_tensor(obs), th.as_tensor(flipped)
        moved, action = model.policy._predict(of, deterministic=True), model.policy._predict(o, deterministic=True)
        assert (moved - sign * action).abs().max() < 1e-5
        for q, qf in zip(model.policy.critic(o, actions), model.policy.critic(of, actions * sign)):
            assert (q - qf).abs().max() < 1e-5 * (1 + q.abs().max())


def test_qrdqn_equiv_cnn_policy_permutes_every_quantile():
    model = QRDQN("EquivCnnPolicy", minigrid_env(), policy_kwargs={"n_quantiles": 5}, learning_starts=16, seed=0)
    model.learn(32)
    obs = views(8)
    perm = model.policy.group_spec.action_permutations()[1]
    with th.no_grad():
        z, zf = (
            model.quantile_net(th.as_tensor(obs)),
            model.quantile_net(th.as_tensor(model.policy.group_spec.transform_obs(1, obs))),
        )
    assert z.shape == (8, 5, 7) and (zf[..., perm] - z).abs().max() < 1e-5 * (1 + z.abs().max())


def test_equiv_cnn_policy_refuses_what_it_cannot_take():
    with pytest.raises(ValueError, match=r"takes images .* use EquivMlpPolicy"):
        PPO("EquivCnnPolicy", "CartPole-v1")
    with pytest.raises(ValueError, match=r"takes images .*, but the observation space is a Dict .*EquivMultiInputPolicy"):
        PPO("EquivCnnPolicy", gym.wrappers.FilterObservation(gym.make("MiniGrid-DoorKey-5x5-v0"), ["image", "direction"]))
    with pytest.raises(ValueError, match="needs features_extractor_class=EquivCnnExtractor"):
        PPO("EquivCnnPolicy", minigrid_env(), policy_kwargs={"features_extractor_class": nn.Identity})
    with pytest.raises(ValueError, match="needs square images, but they are 84 x 60"):
        PPO("EquivCnnPolicy", Wide(), policy_kwargs={"group": image_group("C4")})


class Wide(Frames):
    observation_space = spaces.Box(0, 255, (84, 60, 3), np.uint8)


MINIGRID_YAML = """
MiniGrid-DoorKey-5x5-v0:
  n_timesteps: 256
  policy: 'EquivCnnPolicy'
  env_wrapper: WRAPPERS
"""


@pytest.mark.parametrize(
    ("wrappers", "policies", "message"),
    [
        ("minigrid.wrappers.ImgObsWrapper", "EquivMlpPolicy:CartPole-v1", "group 'CartPole-v1'"),
        (
            "[minigrid.wrappers.OneHotPartialObsWrapper, minigrid.wrappers.ImgObsWrapper]",
            "EquivMlpPolicy",
            "acts on images with 3 channels, and in shape (7, 7, 20) neither",
        ),
        ("null", "EquivMlpPolicy", "wrap the env so that it gives the image alone (MiniGrid: ImgObsWrapper)"),
        ("minigrid.wrappers.ImgObsWrapper", "EquivMlpPolicy,mirror-loss", "no form of MirrorLossMlpPolicy for them"),
    ],
    ids=["flat group", "channels not covered", "Dict observation", "arm without an image form"],
)
def test_compare_refuses_an_image_arm_that_cannot_train_in_one_line(tmp_path, wrappers, policies, message):
    conf = tmp_path / "minigrid.yml"
    conf.write_text(MINIGRID_YAML.replace("WRAPPERS", wrappers))
    work = tmp_path / "work"
    work.mkdir()
    done = cli(
        "compare", "--env", "MiniGrid-DoorKey-5x5-v0", "--conf", str(conf), "--policies", policies, "--out", "out", cwd=work
    )
    assert one_line_exit_2(done) and message in done.stderr, done.stderr
    assert list(work.iterdir()) == []


@pytest.mark.parametrize("algo", [PPO, DQN], ids=["PPO", "DQN"])
def test_an_image_policy_exports_with_the_image_as_input(algo, tmp_path):
    model = algo("EquivCnnPolicy", minigrid_env(), seed=0, policy_kwargs={"normalize_images": False})
    for export_format, name in (("torchscript", "actor.pt"), ("onnx", "actor.onnx")):
        errors = export_actor(model, tmp_path / name, export_format)
        assert errors["predict_error"] < 1e-5 and errors["equivariance_error"] < 1e-5, errors

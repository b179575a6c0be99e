"""
Model files as SB3's own save/load tests use them (every state-dict entry randomised with ``th.rand_like``, saved,
loaded with and without the env, trained on), where they keep their group (the file's data, not the state dict),
files written before that, and how components find a group that a wrapper names (a gait clock, a frame stack).
"""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest
import torch as th
from policy_checks import ALGOS, make
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import sb3_equivariant  # noqa: F401
from sb3_equivariant.construction import GROUP_RECORDS, LEGACY_RECORD_KEY, constructing_algorithm, legacy_records
from sb3_equivariant.groups import find_group, get_group
from sb3_equivariant.metrics import policy_equivariance_error


def observations(model, n: int = 64) -> np.ndarray:
    return np.random.default_rng(3).normal(size=(n, *model.observation_space.shape)).astype(np.float32)


@pytest.mark.parametrize("name", list(ALGOS))
def test_sb3_save_load_with_every_state_entry_randomised(name, tmp_path):
    th.set_num_threads(1)
    model = make(name, device="cpu")
    params = {k: v.clone() for k, v in model.policy.state_dict().items()}
    assert all(v.is_floating_point() for v in params.values())  # what th.rand_like can randomise
    model.policy.load_state_dict({k: th.rand_like(v) for k, v in params.items()})
    randomised = model.policy.state_dict()
    assert all(not th.allclose(params[k], randomised[k]) for k in params)
    obs = observations(model)
    actions = model.predict(obs, deterministic=True)[0]
    assert policy_equivariance_error(model, obs) < 1e-5  # random coefficients are still an equivariant network
    model.save(tmp_path / "model.zip")
    env = make_vec_env(ALGOS[name][1], n_envs=1)
    for loaded in (type(model).load(tmp_path / "model.zip", env=env, device="cpu"), type(model).load(tmp_path / "model")):
        assert all(th.equal(randomised[k], v) for k, v in loaded.policy.state_dict().items())
        assert np.allclose(loaded.predict(obs, deterministic=True)[0], actions, atol=1e-4)
        assert loaded.policy.group_spec.same_matrices(model.policy.group_spec)
    loaded.set_env(env)
    loaded.learn(64)
    assert policy_equivariance_error(loaded, obs) < 1e-5


def test_the_file_keeps_the_group_in_its_data(tmp_path):
    model = PPO("EquivMlpPolicy", "CartPole-v1", n_steps=64, policy_kwargs={"net_arch": [16]}, seed=0)
    model.save(tmp_path / "model.zip")
    with zipfile.ZipFile(tmp_path / "model.zip") as archive:
        data = json.loads(archive.read("data"))
        state = th.load(io.BytesIO(archive.read("policy.pth")), weights_only=True)
    assert data["policy_kwargs"] == {"net_arch": [16]}  # as the user gave them
    record = data[GROUP_RECORDS]["policy_kwargs"]
    assert record["name"] == "CartPole-v1" and np.array_equal(record["obs"], get_group("CartPole-v1").obs.matrices)
    assert LEGACY_RECORD_KEY not in state
    assert legacy_records(tmp_path / "model.zip") is None  # not a file of the earlier form
    assert constructing_algorithm() is None  # outside _setup_model no algorithm is being set up


def _legacy_copy(path, out, record: dict) -> None:
    """The file as earlier versions wrote it: no record in its data, a uint8 record in the policy's state dict."""
    with zipfile.ZipFile(path) as archive, zipfile.ZipFile(out, "w") as copy:
        for item in archive.infolist():
            content = archive.read(item)
            if item.filename == "data":
                data = json.loads(content)
                del data[GROUP_RECORDS]
                content = json.dumps(data).encode()
            elif item.filename == "policy.pth":
                state = th.load(io.BytesIO(content), weights_only=True)
                state[LEGACY_RECORD_KEY] = th.frombuffer(bytearray(json.dumps(record).encode()), dtype=th.uint8)
                buffer = io.BytesIO()
                th.save(state, buffer)
                content = buffer.getvalue()
            copy.writestr(item, content)


def test_a_file_of_the_earlier_form_loads_from_its_state_dict_record(tmp_path):
    model = PPO("EquivMlpPolicy", "CartPole-v1", n_steps=64, policy_kwargs={"net_arch": [16]}, seed=0)
    model.learn(64)
    model.save(tmp_path / "model.zip")
    record = get_group("CartPole-v1").to_record()
    _legacy_copy(tmp_path / "model.zip", tmp_path / "legacy.zip", record)
    assert legacy_records(tmp_path / "legacy.zip") == {"policy_kwargs": record}
    obs = observations(model)
    with open(tmp_path / "legacy.zip", "rb") as file:  # a file object, as load takes it too
        for loaded in (PPO.load(tmp_path / "legacy.zip"), PPO.load(file)):
            assert np.array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
            assert loaded.policy.group_spec.same_matrices(model.policy.group_spec)
    flip_cart = [np.eye(4).tolist(), np.diag([-1.0, -1.0, 1.0, 1.0]).tolist()]  # another group of CartPole's shape
    other = {**record, "obs": flip_cart, "name": "flipped"}
    _legacy_copy(tmp_path / "model.zip", tmp_path / "other.zip", other)
    with pytest.raises(ValueError, match=r"trained with the group 'flipped'.*load them into a policy built with group"):
        model.set_parameters(str(tmp_path / "other.zip"))


def test_wrapper_groups_are_found_by_name():
    clocked = find_group("Walker2d-v5+clock")
    assert clocked is not None and clocked.obs_dim == get_group("Walker2d-v5").obs_dim + 2
    assert find_group("CartPole-v1x3").same_matrices(get_group("CartPole-v1").stacked(3))
    assert find_group("no-such-env") is None and find_group("CartPole-v1x0") is None
    with pytest.raises(KeyError, match=r"NAME\+clock.*NAMExN"):
        get_group("no-such-env")

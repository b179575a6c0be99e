"""
The exported deterministic actor (TorchScript and ONNX) of every algorithm matches ``predict`` and stays exactly
equivariant on observations it was not checked on; a plain actor exports too, and a wrong group is caught.
"""

import numpy as np
import pytest
from policy_checks import ALGOS, make
from stable_baselines3 import SAC

from sb3_equivariant.export import export_actor, verify
from sb3_equivariant.groups import get_group


@pytest.mark.parametrize("kind", ["torchscript", "onnx"])
@pytest.mark.parametrize("name", list(ALGOS))
def test_exported_actors_match_predict_and_stay_equivariant(name, kind, tmp_path):
    model = make(name)
    model.learn(64 if name in ("PPO", "A2C") else 100)
    path = tmp_path / f"actor.{'pt' if kind == 'torchscript' else 'onnx'}"
    errors = export_actor(model, path, kind)
    assert errors["predict_error"] < 1e-5 and errors["equivariance_error"] < 1e-5
    assert verify(model, path, kind, n=64, seed=5)["equivariance_error"] < 1e-5  # other observations, batch 64 and 1


def test_a_plain_actor_exports_and_a_wrong_group_is_caught(tmp_path):
    model = SAC("MlpPolicy", "InvertedPendulum-v5", seed=0, learning_starts=0, policy_kwargs={"net_arch": [16]})
    model.learn(100)
    assert np.isnan(export_actor(model, tmp_path / "plain.onnx")["equivariance_error"])  # plain: predict checked only
    with pytest.raises(ValueError, match=r"off by .*equivariance_error"):
        verify(model, tmp_path / "plain.onnx", "onnx", group=get_group("InvertedPendulum-v5"))

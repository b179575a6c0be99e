"""
Model files written by an earlier implementation of the bases (``tests/data/saved_models``, made by its ``make.py``)
load with today's code and predict what they predicted when written: the coefficients keep their meaning.
"""

import sys
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3 import PPO, SAC

import sb3_equivariant  # noqa: F401

DATA = Path(__file__).resolve().parent / "data" / "saved_models"
sys.path.insert(0, str(DATA))
from make import MODELS, outputs  # noqa: E402

ALGOS = {"ppo": PPO, "sac": SAC}


@pytest.mark.parametrize("name", MODELS)
def test_a_model_saved_before_loads_and_predicts_the_same(name):
    model = ALGOS[name.split("-")[0]].load(DATA / f"{name}.zip", device="cpu")
    saved = np.load(DATA / f"{name}.npz")
    got = outputs(model, saved["obs"])
    for key in ("actions", "values"):
        np.testing.assert_allclose(got[key], saved[key], rtol=1e-6, atol=1e-6, err_msg=key)
    assert np.abs(saved["values"]).max() > 0

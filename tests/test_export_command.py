"""
Exporting a relaxed policy (not exact by design: its equivariance error is reported, its match with ``predict`` is
checked), messages that name the user's file, and ``sb3-equivariant export`` in real child processes.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th
from processes import cli, one_line_exit_2
from stable_baselines3 import PPO

import sb3_equivariant  # noqa: F401
from sb3_equivariant.export import export_actor, verify
from sb3_equivariant.metrics import policy_equivariance_error
from sb3_equivariant.nn import ResidualPathway

OBS = np.random.default_rng(3).normal(size=(32, 3)).astype(np.float32)


@pytest.fixture(scope="module")
def relaxed() -> PPO:
    """A relaxed PPO on Pendulum whose free pathway has left exactness (its weights set as training would move them)."""
    model = PPO("RelaxedEquivMlpPolicy", "Pendulum-v1", n_steps=64, batch_size=64, seed=0, policy_kwargs=dict(net_arch=[16]))
    assert policy_equivariance_error(model, OBS) < 1e-6  # exact at initialisation
    th.manual_seed(0)
    with th.no_grad():
        for pathway in (m for m in model.policy.modules() if isinstance(m, ResidualPathway)):
            for parameter in pathway.free.parameters():
                parameter.add_(0.1 * th.randn_like(parameter))
    assert policy_equivariance_error(model, OBS) > 1e-3
    return model


@pytest.mark.slow
def test_a_relaxed_policy_trained_a_little_exports(tmp_path):
    model = PPO("RelaxedEquivMlpPolicy", "Pendulum-v1", n_steps=128, batch_size=64, seed=0, learning_rate=3e-3,
                policy_kwargs=dict(net_arch=[16, 16], relaxed_weight=0.01)).learn(512)  # fmt: skip
    errors = export_actor(model, tmp_path / "actor.pt", "torchscript")
    assert errors["predict_error"] < 1e-5 and errors["equivariance_error"] > 1e-4


def _run(path: Path, kind: str):
    if kind == "torchscript":
        graph = th.jit.load(str(path))
        return lambda obs: graph(th.as_tensor(obs)).detach().numpy()
    import onnxruntime

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return lambda obs: session.run(None, {"observation": obs})[0]


@pytest.mark.parametrize("kind", ["torchscript", "onnx"])
def test_a_trained_relaxed_policy_exports_and_reports_its_equivariance_error(relaxed, tmp_path, kind):
    path = tmp_path / f"actor.{'pt' if kind == 'torchscript' else 'onnx'}"
    errors = export_actor(relaxed, path, kind)
    assert errors["predict_error"] < 1e-5 and errors["equivariance_error"] > 1e-4
    assert np.allclose(_run(path, kind)(OBS), relaxed.predict(OBS, deterministic=True)[0], atol=1e-5)
    assert verify(relaxed, path, kind, n=64, seed=5)["equivariance_error"] > 1e-4  # measured, not refused
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


def test_a_failed_check_names_the_users_file_and_leaves_it_as_it_was(relaxed, tmp_path, monkeypatch):
    """What is checked still fails: an export that does not match ``predict`` is refused, naming the target."""
    target = tmp_path / "actor.pt"
    target.write_text("the user's old export")
    predict = relaxed.predict
    monkeypatch.setattr(relaxed, "predict", lambda obs, **kw: (predict(obs, **kw)[0] + 0.5, None))
    with pytest.raises(ValueError, match="predict_error") as error:
        export_actor(relaxed, target, "torchscript")
    assert str(target) in str(error.value) and ".partial" not in str(error.value), error.value
    assert target.read_text() == "the user's old export" and [p.name for p in tmp_path.iterdir()] == ["actor.pt"]
    with pytest.raises(ValueError, match="nothing was written") as error:
        export_actor(relaxed, tmp_path / "new.pt", "torchscript")
    assert str(tmp_path / "new.pt") in str(error.value) and ".partial" not in str(error.value)
    assert [p.name for p in tmp_path.iterdir()] == ["actor.pt"]


# ------------------------------------------------------------------------------------------------- the command
@pytest.fixture(scope="module")
def saved(relaxed, tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("saved")
    relaxed.save(folder / "model.zip")
    return folder


@pytest.mark.slow
def test_the_export_command_writes_beside_the_model_and_refuses_to_replace(saved, relaxed, tmp_path):
    (tmp_path / "model.zip").write_bytes((saved / "model.zip").read_bytes())
    done = cli("export", "model.zip", "--algo", "ppo", "--format", "torchscript", cwd=tmp_path)
    assert done.returncode == 0 and "model.pt" in done.stdout and "equivariance error" in done.stdout, done.stderr
    assert np.allclose(_run(tmp_path / "model.pt", "torchscript")(OBS), relaxed.predict(OBS, deterministic=True)[0], atol=1e-5)
    before = (tmp_path / "model.pt").read_bytes()
    done = cli("export", "model.zip", "--algo", "ppo", "--format", "torchscript", cwd=tmp_path)
    assert one_line_exit_2(done) and "model.pt" in done.stderr and "--overwrite" in done.stderr, done.stderr
    assert (tmp_path / "model.pt").read_bytes() == before
    done = cli("export", "model.zip", "--algo", "ppo", "--format", "torchscript", "--overwrite", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    done = cli("export", "model.zip", "--algo", "ppo", "--format", "onnx", "--out", "deploy/actor.onnx", cwd=tmp_path)
    assert done.returncode == 0 and "deploy/actor.onnx" in done.stdout, done.stderr
    onnx_actions = _run(tmp_path / "deploy" / "actor.onnx", "onnx")(OBS)
    assert np.allclose(onnx_actions, relaxed.predict(OBS, deterministic=True)[0], atol=1e-5)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deploy", "model.pt", "model.zip"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["missing.zip", "--algo", "ppo", "--format", "onnx"], "missing.zip"),
        (["model.zip", "--algo", "sac", "--format", "onnx"], "is not a SAC model"),
        (["model.zip", "--algo", "ppo_mask", "--format", "onnx"], "invalid choice: 'ppo_mask'"),
        (["model.zip", "--algo", "ppo", "--format", "tflite"], "invalid choice: 'tflite'"),
        (["model.zip", "--algo", "ppo", "--format", "onnx", "--out", "model.zip", "--overwrite"], "model.zip"),
        (["model.zip", "--algo", "ppo", "--format", "onnx", "--out", "folder"], "folder"),
    ],
)
def test_the_export_command_refuses_bad_input_in_one_line(saved, tmp_path, args, message):
    (tmp_path / "model.zip").write_bytes((saved / "model.zip").read_bytes())
    (tmp_path / "folder").mkdir()
    done = cli("export", *args, cwd=tmp_path)
    assert one_line_exit_2(done) and message in done.stderr, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder", "model.zip"]
    assert (tmp_path / "model.zip").read_bytes() == (saved / "model.zip").read_bytes()


def test_the_export_command_names_the_missing_extra_in_one_line(saved, tmp_path):
    (tmp_path / "model.zip").write_bytes((saved / "model.zip").read_bytes())
    hide = "import sys\nsys.modules['onnx'] = None  # as if not installed\nfrom sb3_equivariant.cli import main\n"
    args = ["export", "model.zip", "--algo", "ppo", "--format", "onnx"]
    done = subprocess.run([sys.executable, "-c", hide + f"main({args!r})"], cwd=tmp_path, capture_output=True, text=True)
    assert one_line_exit_2(done) and 'pip install "sb3-equivariant[export]"' in done.stderr, done.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["model.zip"]

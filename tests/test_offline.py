"""Offline: Minari datasets, context windows, the (equivariant) Decision Transformer, training, evaluation, compare."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import gymnasium as gym
import minari
import numpy as np
import pytest
import torch as th
from processes import CLI, cli, mounted, one_line_exit_2
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from sb3_equivariant.cli import main
from sb3_equivariant.groups import GroupSpec, get_group
from sb3_equivariant.offline import collect as collect_module
from sb3_equivariant.offline.collect import load_episodes, record, write_dataset
from sb3_equivariant.offline.model import DecisionTransformer
from sb3_equivariant.offline.train import DTAgent, dt_train, equivariance_error
from sb3_equivariant.offline.windows import ActionScaler, Episode, StateNormalizer, TrajectoryWindows

FAST = {"hidden": 32, "n_layers": 1, "batch_size": 16, "warmup_steps": 20, "learning_rate": 1e-3, "eval_episodes": 3}


def balance(obs: np.ndarray) -> int:
    """A hand-written CartPole expert (return 500) that is mirror-symmetric."""
    return int(obs[2] + 0.5 * obs[3] > 0)


@pytest.fixture(scope="module")
def cartpole_dataset() -> str:
    """10 expert and 10 epsilon-greedy (30% random) CartPole episodes."""
    rng = np.random.default_rng(0)
    noisy = lambda obs: int(rng.integers(2)) if rng.random() < 0.3 else balance(obs)  # noqa: E731
    buffers = record("CartPole-v1", balance, 10, seed=0) + record("CartPole-v1", noisy, 10, seed=100, start_id=10)
    write_dataset(
        "test/cartpole-mixed-v0",
        buffers,
        "CartPole-v1",
        algorithm_name="scripted",
        ref_min_score=20.0,
        ref_max_score=500.0,
        author="tests",
        description="scripted",
    )
    return "test/cartpole-mixed-v0"


# ------------------------------------------------------------------------------------------------ datasets
def test_dataset_round_trip(cartpole_dataset, datasets_root):
    data = minari.load_dataset(cartpole_dataset)  # local, no network
    assert data.total_episodes == 20
    assert data.storage.metadata["ref_max_score"] == 500.0 and data.storage.metadata["algorithm_name"] == "scripted"
    assert data.recover_environment().spec.id == "CartPole-v1"
    _, episodes = load_episodes(cartpole_dataset)
    assert [len(e) for e in episodes[:10]] == [500] * 10
    assert episodes[0].states.shape == (500, 4) and episodes[0].actions.shape == (500,)
    assert not [p for p in datasets_root.iterdir() if p.name.startswith(".staging")]


def test_failed_write_leaves_nothing(monkeypatch, datasets_root):
    buffers = record("CartPole-v1", balance, 2, seed=0)

    from minari.dataset.minari_storage import MinariStorage

    original_new = MinariStorage.new

    def new(*args, **kwargs):  # a storage interrupted (Ctrl-C) after writing its first episode
        storage = original_new(*args, **kwargs)
        update = storage.update_episodes

        def update_then_interrupt(episodes):
            update(list(episodes)[:1])
            raise KeyboardInterrupt

        storage.update_episodes = update_then_interrupt
        return storage

    monkeypatch.setattr(MinariStorage, "new", staticmethod(new))
    with pytest.raises(KeyboardInterrupt):
        write_dataset("test/interrupted-v0", buffers, "CartPole-v1", algorithm_name="scripted", author="t", description="t")
    assert not (datasets_root / "test" / "interrupted-v0").exists()
    assert not [p for p in datasets_root.iterdir() if p.name.startswith(".staging")]
    assert "test/interrupted-v0" not in minari.list_local_datasets()
    with pytest.raises(FileNotFoundError, match="no Minari dataset"):
        load_episodes("test/interrupted-v0")


def test_collect_rejects_taken_name_before_training(cartpole_dataset, monkeypatch, capsys):
    monkeypatch.setattr(collect_module, "train_agent", lambda *a, **k: pytest.fail("trained before checking the name"))
    for name, message in ((cartpole_dataset, "already exists"), ("x y", "Malformed dataset ID")):
        with pytest.raises(SystemExit) as exit_info:
            main(
                ["collect", "--env", "CartPole-v1", "--algo", "ppo", "--quality", "expert", "--episodes", "2", "--name", name]
            )
        stderr = capsys.readouterr().err
        assert exit_info.value.code == 2 and message in stderr and stderr.count("\n") == 1


def test_missing_and_corrupted_datasets(datasets_root):
    with pytest.raises(FileNotFoundError, match="sb3-equivariant collect"):
        load_episodes("test/never-written-v0")
    buffers = record("CartPole-v1", balance, 1, seed=0)
    write_dataset("test/corrupt-v0", buffers, "CartPole-v1", algorithm_name="scripted", author="t", description="t")
    for path in (datasets_root / "test" / "corrupt-v0" / "data").iterdir():
        if path.suffix == ".hdf5":
            path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ValueError, match=r"unreadable.*minari delete test/corrupt-v0"):
        load_episodes("test/corrupt-v0")


def test_collect_trains_agents(tmp_path):
    """The whole collect path on a tiny budget: an expert trained to a (low) threshold, a medium agent, the mixture."""
    conf = tmp_path / "dt.yml"
    conf.write_text("CartPole-v1:\n  collect:\n    threshold: 40\n    expert_timesteps: 20000\n    medium_timesteps: 512\n")
    main(["collect", "--env", "CartPole-v1", "--algo", "ppo", "--quality", "medium-expert", "--episodes", "4", "--name",
          "test/collected-v0", "--ref-episodes", "3", "--conf", str(conf), "--save-agents", str(tmp_path)])  # fmt: skip
    data = minari.load_dataset("test/collected-v0")
    assert data.total_episodes == 4
    metadata = data.storage.metadata
    assert metadata["ref_max_score"] >= 40 > metadata["ref_min_score"]
    assert "2 medium episodes" in metadata["description"] and "2 expert episodes" in metadata["description"]
    assert (tmp_path / "expert.zip").exists() and (tmp_path / "medium.zip").exists()
    # the saved agents, loaded instead of trained: an expert dataset and a random one
    expert = str(tmp_path / "expert.zip")
    for quality, option in (("expert", "--model"), ("random", "--expert-model")):
        main(["collect", "--env", "CartPole-v1", "--algo", "ppo", "--quality", quality, "--episodes", "2", "--name",
              f"test/{quality}-v0", option, expert, "--ref-episodes", "3", "--conf", str(conf)])  # fmt: skip
        data = minari.load_dataset(f"test/{quality}-v0")
        assert data.total_episodes == 2 and data.storage.metadata["ref_max_score"] >= 40
    assert minari.load_dataset("test/expert-v0").storage.metadata["algorithm_name"] == "PPO (expert: ActorCriticPolicy)"
    assert minari.load_dataset("test/random-v0").storage.metadata["algorithm_name"] == "random"


def test_collect_saves_no_expert_below_its_threshold_and_refuses_an_agent_file_already_there(tmp_path, monkeypatch, capsys):
    conf = tmp_path / "dt.yml"
    conf.write_text("CartPole-v1:\n  collect:\n    threshold: 500\n    expert_timesteps: 256\n")
    agents = tmp_path / "agents"
    args = ["collect", "--env", "CartPole-v1", "--algo", "ppo", "--quality", "expert", "--episodes", "2", "--name",
            "test/below-v0", "--ref-episodes", "2", "--conf", str(conf), "--save-agents", str(agents)]  # fmt: skip
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    assert exit_info.value.code == 1 and "below the threshold" in capsys.readouterr().err
    assert not agents.exists() or not list(agents.iterdir())  # no expert.zip, no part of one
    agents.mkdir(exist_ok=True)
    (agents / "expert.zip").write_text("the user's agent")
    monkeypatch.setattr(collect_module, "train_agent", lambda *a, **k: pytest.fail("trained before checking the folder"))
    for folder, message in ((agents, "expert.zip already exists: nothing was trained"), (agents / "expert.zip", "is a file")):
        with pytest.raises(SystemExit) as exit_info:
            main([*args[:-1], str(folder)])
        stderr = capsys.readouterr().err
        assert exit_info.value.code == 2 and message in stderr and stderr.count("\n") == 1, stderr
    assert (agents / "expert.zip").read_text() == "the user's agent"


# ------------------------------------------------------------------------------------------------ windows
def test_windows_padding_and_contents():
    space = gym.spaces.Box(-3.0, 3.0, (1,), np.float32)
    group = get_group("InvertedPendulum-v5")
    states = np.arange(20, dtype=np.float32).reshape(5, 4)
    episode = Episode(states, np.array([[-3.0], [0.0], [1.5], [3.0], [-1.5]], np.float32), np.ones(5))
    windows = TrajectoryWindows([episode], group, space, context=4, return_scale=10.0)
    w = windows.window(0, 3)  # steps 3 and 4, then the episode ends: two padding steps on the left
    np.testing.assert_array_equal(w["mask"], [0, 0, 1, 1])
    np.testing.assert_array_equal(w["timesteps"], [0, 0, 3, 4])
    np.testing.assert_allclose(w["returns_to_go"][:, 0], [0, 0, 0.2, 0.1])
    np.testing.assert_allclose(w["actions"][:, 0], [0, 0, 1.0, -0.5])
    np.testing.assert_array_equal(w["states"][:2], 0)
    np.testing.assert_allclose(w["states"][2:], windows.normalizer(states[3:]))
    full = windows.window(0, 0)
    np.testing.assert_array_equal(full["mask"], 1)
    np.testing.assert_allclose(full["returns_to_go"][:, 0], [0.5, 0.4, 0.3, 0.2])
    scaler = ActionScaler(space)
    np.testing.assert_allclose(scaler.unscale(scaler.scale(episode.actions)), episode.actions, atol=1e-6)
    assert ActionScaler(gym.spaces.Discrete(2)).scale(np.array([1, 0])).dtype == np.int64
    with pytest.raises(ValueError, match="bounded Box"):
        ActionScaler(gym.spaces.Box(-np.inf, np.inf, (1,)))


def test_windows_sample_episodes_by_length():
    group = GroupSpec.trivial_group(1, 2, "discrete")
    short, long = (Episode(np.zeros((n, 1)), np.zeros(n, np.int64), np.full(n, float(n))) for n in (1, 99))
    windows = TrajectoryWindows([short, long], group, gym.spaces.Discrete(2), context=3)
    batch = windows.sample(2000, np.random.default_rng(0))
    from_short = th.isclose(batch["returns_to_go"][:, -1, 0], th.tensor(1 / 1000)).float().mean()  # its only step
    assert 0.002 < float(from_short) < 0.03
    assert batch["states"].shape == (2000, 3, 1) and batch["actions"].shape == (2000, 3)


def test_symmetrised_normalisation_commutes_with_the_group():
    group = get_group("CartPole-v1")
    states = np.random.default_rng(0).normal(1.0, [1, 2, 3, 4], size=(500, 4))  # a skewed, asymmetric sample
    normalizer = StateNormalizer.fit(group, states)
    np.testing.assert_allclose(normalizer.mean, 0, atol=1e-12)  # the invariant subspace of F = -I is {0}
    for g in range(group.order):
        np.testing.assert_allclose(normalizer(group.transform_obs(g, states)), group.transform_obs(g, normalizer(states)))
    plain = StateNormalizer.fit(GroupSpec.trivial_group(4, 2, "discrete"), states)
    np.testing.assert_allclose(plain.mean, states.mean(0))


# ------------------------------------------------------------------------------------------------ model
def _random_trajectories(group: GroupSpec, batch: int, k: int, rng: np.random.Generator) -> dict[str, th.Tensor]:
    actions = (
        rng.integers(group.action_dim, size=(batch, k))
        if group.action_type == "discrete"
        else rng.uniform(-1, 1, (batch, k, group.action_dim)).astype(np.float32)
    )
    mask = np.ones((batch, k), np.float32)
    mask[0, : k // 2] = 0  # left padding in the first trajectory
    return {
        "states": th.as_tensor(rng.normal(size=(batch, k, group.obs_dim)).astype(np.float32)),
        "actions": th.as_tensor(actions),
        "returns_to_go": th.as_tensor(rng.normal(size=(batch, k, 1)).astype(np.float32)),
        "timesteps": th.as_tensor(rng.integers(0, 50, size=(batch, k))),
        "mask": th.as_tensor(mask),
    }


def _max_equivariance_error(model: DecisionTransformer, group: GroupSpec, batch: dict[str, th.Tensor]) -> float:
    model.eval()
    with th.no_grad():
        out = model(**batch)
        worst = 0.0
        for g in range(group.order):
            moved = dict(batch)
            moved["states"] = th.as_tensor(group.transform_obs(g, batch["states"].numpy()))
            moved["actions"] = th.as_tensor(group.transform_action(g, batch["actions"].numpy()))
            if group.action_type == "discrete":
                expected = th.empty_like(out)
                expected[..., th.as_tensor(group.action_permutations()[g])] = out
            else:
                expected = th.as_tensor(group.transform_action(g, out.numpy()))
            worst = max(worst, float((model(**moved) - expected).abs().max() / (1 + out.abs().max())))
    return worst


@pytest.mark.parametrize("env_id", ["CartPole-v1", "InvertedPendulum-v5"])
def test_equivariant_dt_is_exactly_equivariant(env_id, tmp_path):
    group = get_group(env_id)
    rng = np.random.default_rng(0)
    th.manual_seed(0)
    model = DecisionTransformer(group, hidden=32, n_layers=2, n_heads=2, max_timestep=50)
    for k in (1, 5, 20):
        assert _max_equivariance_error(model, group, _random_trajectories(group, 4, k, rng)) < 1e-5
    # after training steps (dropout on)
    optimizer = th.optim.AdamW(model.parameters(), lr=1e-2)
    for _ in range(20):
        model.train()
        batch = _random_trajectories(group, 8, 10, rng)
        out = model(**batch)
        target = batch["actions"] if group.action_type == "box" else th.randn_like(out)
        loss = (out - target).square().mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    batch = _random_trajectories(group, 4, 20, rng)
    assert _max_equivariance_error(model, group, batch) < 1e-5
    # after save / load, with the same predictions
    space = gym.make(env_id).action_space
    normalizer = StateNormalizer.fit(group, rng.normal(size=(100, group.obs_dim)))
    agent = DTAgent(
        model,
        env_id,
        "equiv-dt",
        normalizer=normalizer,
        scaler=ActionScaler(space),
        context=20,
        return_scale=1000.0,
        target_return=1000.0,
        dataset="none",
    )
    agent.save(tmp_path / "m.pt")
    loaded = DTAgent.load(tmp_path / "m.pt")
    assert _max_equivariance_error(loaded.model, group, batch) < 1e-5
    with th.no_grad():
        th.testing.assert_close(loaded.model(**batch), model.eval()(**batch), rtol=0, atol=0)


def test_trivial_group_dt_is_a_standard_dt():
    """The trivial group: no constraint, no gather; the equivariant DT is forced to 0 where the standard one is not."""
    mirror = get_group("InvertedPendulum-v5")
    trivial = GroupSpec.trivial_group(4, 1)
    hidden, layers = 32, 2
    standard = DecisionTransformer(trivial, hidden=hidden, n_layers=layers)
    assert standard.maps.plain
    # nn.Linear counts: 3 embeddings, 4 maps per block, the head; LayerNorm gain + shift: embedding, 2 per block, final
    linear = (1 + 1) * hidden + (4 + 1) * hidden + (1 + 1) * hidden
    block = (hidden + 1) * 3 * hidden + (hidden + 1) * hidden + (hidden + 1) * 4 * hidden + (4 * hidden + 1) * hidden
    norms = 2 * hidden * (2 + 2 * layers)
    assert sum(p.numel() for p in standard.parameters()) == linear + layers * block + (hidden + 1) * 1 + norms
    equivariant = DecisionTransformer(mirror, hidden=hidden, n_layers=layers)
    rng = np.random.default_rng(0)
    for model in (standard, equivariant):  # fit a constant, asymmetric action
        optimizer = th.optim.AdamW(model.parameters(), lr=3e-3)
        for _ in range(100):
            batch = _random_trajectories(trivial, 16, 5, rng)
            loss = (model.train()(**batch) - 0.5).square().mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    zero = {k: th.zeros_like(v) for k, v in _random_trajectories(trivial, 2, 5, rng).items()}
    zero["mask"] = th.ones_like(zero["mask"])
    with th.no_grad():
        assert float(equivariant.eval()(**zero).abs().max()) < 1e-6  # odd in (states, actions): 0 at 0
        assert float(standard.eval()(**zero).mean()) > 0.3


def test_dt_rejects_bad_sizes():
    with pytest.raises(ValueError, match="multiple of the group order"):
        DecisionTransformer(get_group("CartPole-v1"), hidden=33)
    with pytest.raises(ValueError, match="split evenly into heads"):
        DecisionTransformer(get_group("CartPole-v1"), hidden=32, n_heads=3)


# ------------------------------------------------------------------------------------------------ training
@pytest.mark.slow
def test_dt_train_learns_logs_and_evaluates(cartpole_dataset, tmp_path, capsys):
    """A tiny DT imitates the CartPole expert; the loss falls; TensorBoard keys; dt-eval on the checkpoint."""
    out = tmp_path / "dt"
    main(["dt-train", "--dataset", cartpole_dataset, "--model", "dt", "--steps", "300", "--out", str(out),
          "--eval-freq", "100", *[f"--{k.replace('_', '-')}={v}" for k, v in FAST.items()]])  # fmt: skip
    result = json.loads((out / "result.json").read_text())
    assert result["eval_timesteps"] == [100, 200, 300]
    assert result["losses"][-1] < result["losses"][0]
    assert max(result["eval_returns"]) >= 400
    assert result["equivariance"]["policy"][-1] > 1e-4  # the standard DT is not equivariant
    events = EventAccumulator(str(out / "tb")).Reload()
    assert {"train/loss", "eval/mean_return", "eval/normalized_score", "equivariance/policy"} <= set(events.Tags()["scalars"])
    capsys.readouterr()
    main(["dt-eval", "--checkpoint", str(out / "model.pt"), "--eval-episodes", "2"])
    printed = capsys.readouterr().out
    assert "normalised score" in printed and "its training was stopped" not in printed


@pytest.mark.slow
def test_dt_eval_says_when_a_checkpoint_is_of_a_training_stopped_by_ctrl_c(cartpole_dataset, tmp_path):
    fast = [f"--{k.replace('_', '-')}={v}" for k, v in {**FAST, "eval_episodes": 1}.items()]
    trainer = subprocess.Popen([*CLI, "dt-train", "--dataset", cartpole_dataset, "--model", "dt", "--steps", "100000",
                                "--eval-freq", "10", "--out", "dt", *fast], cwd=tmp_path, start_new_session=True,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.monotonic() + 120
    while not (tmp_path / "dt" / "model.pt").exists():  # an evaluation saved a checkpoint
        assert trainer.poll() is None and time.monotonic() < deadline, trainer.communicate()
        time.sleep(0.1)
    os.killpg(trainer.pid, signal.SIGINT)
    _, stderr = trainer.communicate(timeout=60)
    assert trainer.returncode == 130, stderr
    done = cli("dt-eval", "--checkpoint", "dt/model.pt", "--eval-episodes", "1", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert re.search(r"dt/model.pt is of gradient step [1-9]\d* of 100000: its training was stopped", done.stdout), done.stdout


def test_equiv_dt_train_stays_equivariant(cartpole_dataset, tmp_path):
    result = dt_train(cartpole_dataset, "equiv-dt", 60, 1, tmp_path, eval_freq=30, **{**FAST, "eval_episodes": 1})
    assert max(result["equivariance"]["policy"]) < 1e-5
    agent = DTAgent.load(tmp_path / "model.pt")
    _, episodes = load_episodes(cartpole_dataset)
    windows = TrajectoryWindows(episodes, agent.model.group, gym.spaces.Discrete(2), context=20)  # the agent's statistics
    np.testing.assert_array_equal(windows.normalizer.mean, agent.normalizer.mean)
    assert equivariance_error(agent, get_group("CartPole-v1"), windows.sample(8, np.random.default_rng(0))) < 1e-5


@pytest.mark.slow
def test_dt_train_writes_only_a_missing_empty_or_its_own_folder(cartpole_dataset, tmp_path):
    """A folder of the user's is never written; a model is replaced only with --overwrite, which keeps the user's files."""
    args = ["dt-train", "--dataset", cartpole_dataset, "--model", "dt", "--steps", "2", "--eval-freq", "2",
            "--eval-episodes", "1", "--hidden", "16", "--n-layers", "1", "--batch-size", "8", "--out", "model"]  # fmt: skip
    folder = tmp_path / "model"
    folder.mkdir()
    (folder / "result.json").write_text("the user's")
    for overwrite in ([], ["--overwrite"]):
        done = cli(*args, *overwrite, cwd=tmp_path)
        assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
        assert "is not empty and was not made by dt-train" in done.stderr
        assert sorted(p.name for p in folder.iterdir()) == ["result.json"]
        assert (folder / "result.json").read_text() == "the user's"
    (folder / "result.json").unlink()
    assert cli(*args, cwd=tmp_path).returncode == 0
    model = (folder / "model.pt").read_bytes()
    (folder / "notes.md").write_text("the user's")
    done = cli(*args, "--seed", "1", cwd=tmp_path)
    assert done.returncode == 2 and "holds what dt-train wrote before" in done.stderr and "--overwrite" in done.stderr
    assert (folder / "model.pt").read_bytes() == model
    done = cli(*args, "--seed", "1", "--overwrite", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "--overwrite kept what dt-train did not write: notes.md" in done.stdout
    assert json.loads((folder / "result.json").read_text())["seed"] == 1 and (folder / "notes.md").read_text() == "the user's"
    assert len(list((folder / "tb").iterdir())) == 1  # one run's events, not two mixed
    assert sorted(p.name for p in folder.iterdir()) == ["manifest.json", "model.pt", "notes.md", "result.json", "tb"]


def test_dt_train_refuses_a_folder_it_cannot_write_before_it_reads_the_dataset(tmp_path):
    """On a read-only file system: one line naming the folder, not the (missing) dataset, which was never opened."""
    out = tmp_path / "disk" / "model"
    command = " ".join([*CLI, "dt-train", "--dataset", "nowhere/nothing-v0", "--model", "dt", "--out", str(out)])
    done = mounted(tmp_path, f"mount -o remount,ro {tmp_path / 'disk'} && {command}")
    assert one_line_exit_2(done), done.stderr
    assert f"the model folder {out} cannot be written: Read-only file system" in done.stderr, done.stderr
    assert "nowhere/nothing-v0" not in done.stderr


@pytest.mark.slow
def test_dt_compare_refuses_to_resume_on_a_dataset_written_again_under_its_name(datasets_root, tmp_path, capsys):
    def written(seed: int) -> None:  # two episodes of 500 steps: the same size whatever the seed
        buffers = record("CartPole-v1", balance, 2, seed=seed)
        write_dataset("test/again-v0", buffers, "CartPole-v1", algorithm_name="scripted", author="t", description="t",
                      ref_min_score=20.0, ref_max_score=500.0)  # fmt: skip

    written(0)
    args = ["dt-compare", "--dataset", "test/again-v0", "--models", "dt", "--seeds", "1", "--steps", "4", "--jobs", "1",
            "--out", str(tmp_path / "cmp"), "--eval-freq", "4", "--eval-episodes", "1", "--hidden", "8", "--n-layers", "1",
            "--batch-size", "4"]  # fmt: skip
    main(args)
    minari.delete_dataset("test/again-v0")
    written(1)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        main([*args[:6], "2", *args[7:]])  # a seed more: the first one would be counted from the other data
    stderr = capsys.readouterr().err
    assert exit_info.value.code == 2 and "dataset_digest was" in stderr and stderr.count("\n") == 1, stderr


@pytest.mark.slow
def test_dt_compare_tiny(cartpole_dataset, tmp_path, capsys):
    out = tmp_path / "cmp"
    fast = ["--eval-freq", "20", "--eval-episodes", "1", "--hidden", "16", "--n-layers", "1", "--batch-size", "8"]
    args = [
        "dt-compare",
        "--dataset",
        cartpole_dataset,
        "--seeds",
        "1",
        "--steps",
        "40",
        "--jobs",
        "2",
        "--out",
        str(out),
        *fast,
    ]
    main(args)
    summary = (out / "summary.md").read_text()
    assert "Gradient steps to threshold, equiv-dt / dt" in summary and "no intervals: an arm has 1 seed" in summary
    assert (out / "learning_curves.png").exists() and (out / "equivariance.pdf").exists()
    assert Path(out / "runs" / "equiv-dt" / "seed0" / "dt" / "model.pt").exists()
    record = json.loads((out / "runs" / "dt" / "seed0" / "result.json").read_text())
    assert record["status"] == "finished" and record["eval_timesteps"] == [20, 40]
    # a record that says finished but holds no evaluations (as from `dt-train --steps 0` once) is run again
    (out / "runs" / "dt" / "seed0" / "result.json").write_text(
        json.dumps({**record, "eval_timesteps": [], "eval_returns": []})
    )
    capsys.readouterr()
    main(args)
    assert "2 runs: 1 already finished, 1 to go" in capsys.readouterr().out
    assert json.loads((out / "runs" / "dt" / "seed0" / "result.json").read_text())["eval_timesteps"] == [20, 40]

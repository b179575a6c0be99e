"""
Comparisons as a user runs them: real ``sb3-equivariant`` processes, real signals, real rl_zoo3 children. A run counts
only when complete; interrupts stop everything and the same command resumes; one writer per folder; other settings
refused; bad options rejected in one line before anything is created.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from processes import CLI, ROOT, alive, children, cli, records

pytestmark = pytest.mark.slow

TINY = ["compare", "--policies", "EquivMlpPolicy", "--seeds", "2", "--timesteps", "2048", "--eval-freq", "512",
        "--eval-episodes", "1", "--jobs", "2", "--out", "out"]  # fmt: skip


def logged_episodes(run: Path) -> int:
    path = run / "episodes.csv"
    return len(path.read_text().splitlines()) - 1 if path.exists() else 0


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """A finished comparison: EquivMlpPolicy, 2 seeds x 2048 steps (8 PPO rollouts), an evaluation every 512."""
    cwd = tmp_path_factory.mktemp("tiny")
    done = cli(*TINY, cwd=cwd)
    assert done.returncode == 0, done.stderr
    return cwd / "out"


def copy_of(tiny: Path, tmp_path: Path) -> Path:
    shutil.copytree(tiny, tmp_path / "out")
    return tmp_path / "out"


# ------------------------------------------------------------------------------------------------ interrupts
@pytest.mark.parametrize("how", ["SIGINT to the process group", "SIGTERM to the parent"])
def test_interrupt_stops_every_run_records_nothing_partial_and_the_same_command_resumes(tmp_path, how):
    args = ["compare", "--policies", "EquivMlpPolicy", "--seeds", "2", "--timesteps", "20000", "--eval-freq", "2000",
            "--eval-episodes", "2", "--jobs", "2", "--out", "out"]  # fmt: skip
    parent = subprocess.Popen(
        [*CLI, *args], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    runs = [tmp_path / "out" / "runs" / "EquivMlpPolicy" / f"seed{seed}" for seed in (0, 1)]
    deadline = time.monotonic() + 120
    while not all(logged_episodes(run) > 0 for run in runs):  # both runs are training
        assert parent.poll() is None and time.monotonic() < deadline, parent.communicate()
        time.sleep(0.1)
    trainers = children(parent.pid)
    assert len(trainers) == 2
    if how.startswith("SIGINT"):
        os.killpg(parent.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
    else:
        parent.send_signal(signal.SIGTERM)
    _, stderr = parent.communicate(timeout=60)
    assert parent.returncode == (130 if how.startswith("SIGINT") else 143), stderr
    assert "0 of 2 runs finished; 2 runs stopped and not recorded. Re-run the same command to resume." in stderr
    assert "Traceback" not in stderr
    assert not any(alive(pid) for pid in trainers)
    assert records(tmp_path / "out") == {}
    resumed = cli(*args, cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert "2 runs: 0 already finished, 2 to go" in resumed.stdout
    grid = list(range(2000, 20001, 2000))  # PPO trains whole rollouts: 20,224 steps, 10 evaluations
    for record in records(tmp_path / "out").values():
        assert record["status"] == "finished" and record["eval_timesteps"] == grid and record["timesteps"] >= 20000
    assert len((tmp_path / "out" / "eval_returns.csv").read_text().splitlines()) == 1 + 2 * len(grid)


def test_a_killed_runner_takes_its_children_with_it(tmp_path):
    parent = subprocess.Popen(
        [*CLI, *TINY[:-1], "out", "--timesteps", "50000"],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 60
    while len(children(parent.pid)) < 2:
        assert time.monotonic() < deadline
        time.sleep(0.1)
    trainers = children(parent.pid)
    parent.kill()  # SIGKILL: no handler runs in the runner
    parent.wait()
    deadline = time.monotonic() + 30
    while any(alive(pid) for pid in trainers):
        assert time.monotonic() < deadline, "a run went on training after its runner was killed"
        time.sleep(0.1)


# ------------------------------------------------------------------------------------------------ one writer, same settings
def test_a_second_process_on_the_same_folder_is_refused_at_once(tmp_path):
    args = [*TINY[:-1], "out", "--timesteps", "8000", "--eval-freq", "1000"]
    first = subprocess.Popen([*CLI, *args], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not (tmp_path / "out" / "settings.json").exists():
        assert time.monotonic() < deadline
        time.sleep(0.1)
    start = time.monotonic()
    second = cli(*args, cwd=tmp_path)
    assert second.returncode == 2 and time.monotonic() - start < 30
    assert second.stderr.count("\n") == 1 and f"is in use by process {first.pid}" in second.stderr
    assert second.stdout == ""
    _, stderr = first.communicate(timeout=300)
    assert first.returncode == 0, stderr
    for name, record in records(tmp_path / "out").items():
        assert record["eval_timesteps"] == list(range(1000, 8001, 1000)), name
        episodes = np.loadtxt(tmp_path / "out" / "runs" / name / "episodes.csv", delimiter=",", skiprows=1)
        assert (np.diff(episodes[:, 0]) >= 0).all()  # one writer: timesteps never go backwards


def test_other_settings_are_refused_naming_them_and_overwrite_starts_again(tiny, tmp_path):
    out = copy_of(tiny, tmp_path)
    before = records(out)
    refused = cli(*TINY[:-1], "out", "--timesteps", "1024", cwd=tmp_path)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1
    assert "timesteps was 2048, now 1024" in refused.stderr and "--overwrite" in refused.stderr
    refused = cli(*TINY, "--eval-episodes", "2", cwd=tmp_path)
    assert refused.returncode == 2 and "eval_episodes was 1, now 2" in refused.stderr
    assert records(out) == before
    again = cli(*TINY[:-1], "out", "--timesteps", "1024", "--overwrite", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert "0 already finished, 2 to go" in again.stdout
    assert all(r["eval_timesteps"] == [512, 1024] for r in records(out).values())
    assert json.loads((out / "settings.json").read_text())["timesteps"] == 1024


def test_resume_keeps_finished_runs_and_adds_seeds(tiny, tmp_path):
    out = copy_of(tiny, tmp_path)
    done = cli(*TINY[:-1], "out", "--seeds", "3", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "3 runs: 2 already finished, 1 to go" in done.stdout
    assert records(out)["EquivMlpPolicy/seed0"] == records(tiny)["EquivMlpPolicy/seed0"]


def test_incomplete_records_and_stale_rl_zoo3_folders_are_never_read(tiny, tmp_path):
    out = copy_of(tiny, tmp_path)
    seed0, seed1 = out / "runs" / "EquivMlpPolicy" / "seed0", out / "runs" / "EquivMlpPolicy" / "seed1"
    # seed 0: a record missing an evaluation (as from an interrupted run)
    record = json.loads((seed0 / "result.json").read_text())
    record["eval_timesteps"], record["eval_returns"] = record["eval_timesteps"][:-1], record["eval_returns"][:-1]
    (seed0 / "result.json").write_text(json.dumps(record))
    # seed 1: no record, and stale rl_zoo3 experiments beside the one a new run writes, as a runner killed while the run
    # was in flight leaves them (the folder is open in the manifest: all of its content is the comparison's)
    (seed1 / "result.json").unlink()
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["open"].append("runs/EquivMlpPolicy/seed1")
    (out / "manifest.json").write_text(json.dumps(manifest))
    for stale in ("CartPole-v1_9", "CartPole-v1_10"):
        folder = seed1 / "zoo" / "ppo" / stale
        folder.mkdir(parents=True)
        np.savez(folder / "evaluations.npz", timesteps=np.array([512, 1024, 1536, 2048]), results=np.full((4, 1), 12345.0))
    done = cli(*TINY, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "2 runs: 0 already finished, 2 to go" in done.stdout
    for record in records(out).values():
        assert record["eval_timesteps"] == [512, 1024, 1536, 2048] and 12345.0 not in record["eval_returns"]
    assert sorted(p.name for p in (seed1 / "zoo" / "ppo").iterdir()) == ["CartPole-v1_1"]


def test_a_run_resumes_beside_a_file_the_user_put_into_its_rl_zoo3_folder(tiny, tmp_path):
    out = copy_of(tiny, tmp_path)
    seed1 = out / "runs" / "EquivMlpPolicy" / "seed1"
    (seed1 / "result.json").unlink()
    (seed1 / "zoo" / "ppo" / "CartPole-v1_1" / "notes.md").write_text("the user's")
    done = cli(*TINY, cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "kept in" in done.stdout and "notes.md" in done.stdout
    assert records(out)["EquivMlpPolicy/seed1"]["status"] == "finished"
    assert sorted(p.name for p in (seed1 / "zoo" / "ppo").iterdir()) == ["CartPole-v1_1", "CartPole-v1_2"]
    assert (seed1 / "zoo" / "ppo" / "CartPole-v1_1" / "notes.md").read_text() == "the user's"


# ------------------------------------------------------------------------------------------------ failures
def test_an_arm_whose_runs_all_fail_exits_non_zero_and_the_summary_lists_it(tmp_path):
    conf = tmp_path / "ppo.yml"
    text = (ROOT / "hyperparams" / "ppo.yml").read_text()
    conf.write_text(text.replace("CartPole-v1:\n", "CartPole-v1:\n  policy_kwargs: 'dict(net_arch=[63])'\n", 1))
    done = cli("compare", "--seeds", "1", "--timesteps", "1000", "--eval-freq", "500", "--eval-episodes", "1",
               "--conf", str(conf), "--out", "out", cwd=tmp_path)  # fmt: skip
    assert done.returncode == 1
    assert done.stderr.count("\n") == 1 and "1 run failed and no finished run of EquivMlpPolicy" in done.stderr
    summary = (tmp_path / "out" / "summary.md").read_text()
    assert "| EquivMlpPolicy | 0 | no finished runs |" in summary and "| MlpPolicy | 1 |" in summary
    assert "## Failed runs" in summary and "EquivMlpPolicy seed 0: exit code 1:" in summary and "63" in summary


COLLECT = ["collect", "--env", "CartPole-v1", "--algo", "ppo", "--quality", "expert", "--name", "test/x-v0"]
BAD_OPTIONS = {
    "compare --timesteps 0": ["compare", "--timesteps", "0"],
    "compare --timesteps -100": ["compare", "--timesteps", "-100"],
    "compare --jobs 0": ["compare", "--jobs", "0"],
    "compare --seeds 0": ["compare", "--seeds", "0"],
    "compare --policies ,": ["compare", "--policies", ","],
    "compare --policies Equiv": ["compare", "--policies", "Equiv"],
    "compare --threshold nan": ["compare", "--threshold", "nan"],
    "compare --eval-freq 0": ["compare", "--eval-freq", "0"],
    "compare --eval-freq above the budget": ["compare", "--timesteps", "1000", "--eval-freq", "5000"],
    "compare --eval-episodes 0": ["compare", "--eval-episodes", "0"],
    "compare --conf missing": ["compare", "--conf", "missing.yml"],
    "compare --env without a YAML entry": ["compare", "--env", "MountainCar-v0"],
    "generalize --coordinate 9": ["generalize", "--coordinate", "9", "--timesteps", "1000"],
    "generalize --eval-episodes 0": ["generalize", "--eval-episodes", "0"],
    "dt-train --steps 0": ["dt-train", "--dataset", "test/cartpole-v0", "--steps", "0"],
    "dt-train --eval-freq 0": ["dt-train", "--dataset", "test/cartpole-v0", "--eval-freq", "0"],
    "dt-train --batch-size 0": ["dt-train", "--dataset", "test/cartpole-v0", "--batch-size", "0"],
    "dt-train --context 0": ["dt-train", "--dataset", "test/cartpole-v0", "--context", "0"],
    "dt-train --return-scale 0": ["dt-train", "--dataset", "test/cartpole-v0", "--return-scale", "0"],
    "dt-train --dropout 1": ["dt-train", "--dataset", "test/cartpole-v0", "--dropout", "1"],
    "dt-train a missing dataset": ["dt-train", "--dataset", "test/missing-v0", "--steps", "10"],
    "dt-compare --seeds 0": ["dt-compare", "--dataset", "test/cartpole-v0", "--seeds", "0"],
    "dt-eval --eval-episodes 0": ["dt-eval", "--checkpoint", "CHECKPOINT", "--eval-episodes", "0"],
    "dt-eval a missing checkpoint": ["dt-eval", "--checkpoint", "missing.pt"],
    "collect --ref-episodes 0": [*COLLECT, "--episodes", "2", "--ref-episodes", "0"],
    "collect --episodes 0": [*COLLECT, "--episodes", "0"],
    "train --algo ddpg (no YAML file)": ["train", "--algo", "ddpg", "--env", "Pendulum-v1"],
    "train --algo=ddpg": ["train", "--algo=ddpg", "--env", "Pendulum-v1"],
}


@pytest.fixture(scope="module")
def bad_option_runs(tmp_path_factory) -> dict[str, tuple[subprocess.CompletedProcess, Path]]:
    """Every bad command line, each in an empty folder of its own, all at once."""
    root = tmp_path_factory.mktemp("bad")
    checkpoint = root / "model.pt"
    checkpoint.write_bytes(b"not read: the options are checked first")
    env = {**os.environ, "MINARI_DATASETS_PATH": str(root / "minari")}
    started = {}
    for i, (name, args) in enumerate(BAD_OPTIONS.items()):
        cwd = root / f"case{i}"
        cwd.mkdir()
        args = [str(checkpoint) if a == "CHECKPOINT" else a for a in args]
        process = subprocess.Popen([*CLI, *args], cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        started[name] = (process, cwd)
    done = {}
    for name, (process, cwd) in started.items():
        stdout, stderr = process.communicate(timeout=300)
        done[name] = (subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr), cwd)
    assert not (root / "minari").exists() or not any((root / "minari").iterdir())
    return done


@pytest.mark.parametrize("name", list(BAD_OPTIONS))
def test_a_bad_option_is_one_line_exit_2_and_creates_nothing(bad_option_runs, name):
    done, cwd = bad_option_runs[name]
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert done.stderr.count("\n") == 1 and "error: " in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert list(cwd.iterdir()) == []


# ------------------------------------------------------------------------------------------------ statistics


# ------------------------------------------------------------------------------------------------ collect
WRITER = """
import sys
import numpy as np
from minari.data_collector.episode_buffer import EpisodeBuffer
from sb3_equivariant.offline.collect import write_dataset

rng = np.random.default_rng(0)
buffers = [
    EpisodeBuffer(id=i, seed=i, observations=rng.normal(size=(501, 4)).astype(np.float32), actions=rng.integers(2, size=500),
                  rewards=[1.0] * 500, terminations=[False] * 499 + [True], truncations=[False] * 500)
    for i in range(3000)
]
write_dataset("test/big-v0", buffers, "CartPole-v1", algorithm_name="x", author="t", description="t")
"""


def test_collect_after_a_collection_killed_while_writing_leaves_no_staging_folder(tmp_path):
    from stable_baselines3 import PPO

    root = tmp_path / "minari"
    env = {**os.environ, "MINARI_DATASETS_PATH": str(root)}
    writer = subprocess.Popen([sys.executable, "-c", WRITER], env=env)
    deadline = time.monotonic() + 120
    while not list(root.glob(".staging-*/**/*.hdf5")):  # the episodes are being written
        assert writer.poll() is None and time.monotonic() < deadline
        time.sleep(0.02)
    writer.kill()  # SIGKILL while the dataset is being written
    writer.wait()
    assert list(root.glob(".staging-*")) and not (root / "test" / "big-v0").exists()
    PPO("MlpPolicy", "CartPole-v1", seed=0).save(tmp_path / "agent.zip")  # an untrained agent: below the expert threshold
    args = ["collect", "--env", "CartPole-v1", "--algo", "ppo", "--quality", "expert", "--episodes", "1",
            "--name", "test/next-v0", "--model", str(tmp_path / "agent.zip"), "--ref-episodes", "2"]  # fmt: skip
    refused = cli(*args, cwd=tmp_path, env=env)
    assert refused.returncode == 1 and "--allow-below-threshold" in refused.stderr and refused.stderr.count("\n") == 1
    done = cli(*args, "--allow-below-threshold", cwd=tmp_path, env=env)
    assert done.returncode == 0, done.stderr
    assert (root / "test" / "next-v0" / "data").exists()
    assert not list(root.glob(".staging-*"))


# ------------------------------------------------------------------------------------------------ the runner itself
CHILD = """
import json, sys, time
folder, steps = sys.argv[1], int(sys.argv[2])
for step in range(1, steps + 1):
    with open(folder + "/progress", "w") as f:
        f.write(str(step))
    time.sleep(0.05)
result = {"arm": sys.argv[3], "seed": int(sys.argv[4]), "eval_timesteps": list(range(1, steps + 1)),
          "eval_returns": [float(step) for step in range(1, steps + 1)], "episodes": {}, "equivariance": {}}
with open(folder + "/result.json", "w") as f:
    json.dump(result, f)
"""


def test_a_run_process_gets_one_thread_per_numerical_library(tmp_path, monkeypatch):
    from sb3_equivariant.experiments.backends import ONE_THREAD, start_process

    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "8")  # overridden: a run is one core's work
    monkeypatch.setenv("SB3_EQUIVARIANT_KEPT", "yes")  # the rest of the environment is passed on
    show = f"import json, os; print(json.dumps({{k: os.environ.get(k) for k in {[*ONE_THREAD, 'SB3_EQUIVARIANT_KEPT']}}}))"
    with (tmp_path / "log.txt").open("w") as log:
        assert start_process([sys.executable, "-c", show], log).wait() == 0
    seen = json.loads((tmp_path / "log.txt").read_text())
    assert seen == {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "SB3_EQUIVARIANT_KEPT": "yes"}


def test_runner_reports_progress_with_an_eta_for_its_jobs_and_refuses_incomplete_output(tmp_path, capsys):
    from sb3_equivariant.experiments.folder import output_folder
    from sb3_equivariant.experiments.runner import Runner
    from sb3_equivariant.experiments.runs import Run, RunKind

    def steps(run: Run) -> int:
        return 10 if run.arm == "short" else 40  # the "short" arm stops before its budget

    spec = RunKind(
        command=lambda run: [sys.executable, "-c", CHILD, str(run.dir), str(steps(run)), run.arm, str(run.seed)],
        read=lambda run: json.loads(run.record.read_text()),
        incomplete=lambda result: None if len(result["eval_timesteps"]) == 40 else f"{len(result['eval_timesteps'])} of 40",
        progress=lambda run: int((run.dir / "progress").read_text()),
        budget=40,
        unit="steps",
    )
    runs = [Run(arm, seed, tmp_path) for arm in ("full", "short") for seed in range(2)]
    settings = {"command": "compare", "version": "0", "arms": {"full": {}, "short": {}}}
    with output_folder(tmp_path, settings) as folder:
        results, failures = Runner(spec, 2, folder, progress_every=0.5).run_all(runs)
    printed = capsys.readouterr().out
    assert [(r["arm"], r["seed"]) for r in results] == [("full", 0), ("full", 1)]
    logs = [tmp_path / "runs" / "short" / f"seed{s}" / "log.txt" for s in (0, 1)]
    assert failures == [f"short seed {s}: incomplete, not recorded: 10 of 40 (log: {log})" for s, log in enumerate(logs)]
    assert not (tmp_path / "runs" / "short" / "seed0" / "result.json").read_text().count("finished")
    assert "start full seed 0 (1/4)" in printed and "in flight: full seed 0 at " in printed and "/40 steps" in printed
    assert "s to go" in printed
    # the resumed runner keeps the finished runs and runs the others again from scratch
    with output_folder(tmp_path, settings) as folder:
        results, failures = Runner(spec, 2, folder).run_all(runs)
    assert "4 runs: 2 already finished, 2 to go" in capsys.readouterr().out and len(failures) == 2


def test_a_backend_stops_only_its_own_jobs_and_ray_starts_only_when_connected(tmp_path):
    from sb3_equivariant.experiments.backends import Job, ProcessBackend
    from sb3_equivariant.experiments.ray_backend import RayBackend
    from sb3_equivariant.experiments.runs import Run, RunKind

    class Foreign(Job):
        def poll(self) -> int | None:
            return 0

    with pytest.raises(TypeError, match="not those of MlpPolicy seed 0"):
        ProcessBackend().stop([Foreign(Run("MlpPolicy", 0, tmp_path))])
    pytest.importorskip("ray")
    spec = RunKind(
        command=lambda run: ["true"], read=lambda run: {}, incomplete=lambda result: None, progress=lambda run: None, budget=1
    )
    with pytest.raises(RuntimeError, match="only inside its with block"):
        RayBackend("local").start(Run("MlpPolicy", 0, tmp_path), spec)

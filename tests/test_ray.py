"""
Comparisons on Ray as a user runs them: real ``sb3-equivariant`` drivers on a real Ray instance bound to 127.0.0.1.
The same seeds give the same results as local runs; an interrupt cancels every task and records nothing; a worker
that dies has its run retried; a missing extra or a bad address is one line.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from processes import CLI, records
from processes import cli as run_cli

from sb3_equivariant.experiments.ray_backend import SCRATCH

pytestmark = [pytest.mark.ray, pytest.mark.slow]

ENV = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
TINY = ["compare", "--policies", "EquivMlpPolicy,MlpPolicy", "--seeds", "2", "--timesteps", "2048", "--eval-freq", "512",
        "--eval-episodes", "1", "--jobs", "2"]  # fmt: skip


def cli(*args: str, cwd: Path, timeout: float = 300, **env: str) -> subprocess.CompletedProcess:
    return run_cli(*args, cwd=cwd, timeout=timeout, env={**ENV, **env})


@pytest.fixture(scope="module")
def cluster():
    """A Ray instance on 127.0.0.1 with 2 CPUs, shared by the module's drivers (``--ray ADDRESS``)."""
    ray = pytest.importorskip("ray")
    context = ray.init(
        address="local",
        _node_ip_address="127.0.0.1",
        num_cpus=2,
        include_dashboard=False,
        object_store_memory=200 * 1024**2,
        log_to_driver=False,
    )
    yield context.address_info["gcs_address"]
    ray.shutdown()


def trainers() -> list:
    """The training processes that Ray tasks started under this process (the instance's raylet is its child)."""
    import psutil

    found = []
    for process in psutil.Process().children(recursive=True):
        try:
            command = " ".join(process.cmdline())
        except psutil.Error:
            continue
        if "sb3_equivariant.experiments.zoo_train" in command and SCRATCH in command:
            found.append(process)
    return found


def wait_for_trainers(n: int, driver: subprocess.Popen, timeout: float = 120) -> list:
    deadline = time.monotonic() + timeout
    while len(found := trainers()) < n:
        assert driver.poll() is None and time.monotonic() < deadline, driver.communicate()
        time.sleep(0.2)
    return found


# ------------------------------------------------------------------------------------------------ same results
def test_a_comparison_on_ray_gives_the_local_backends_results_for_the_same_seeds(tmp_path):
    pytest.importorskip("ray")
    local = cli(*TINY, "--out", "local", cwd=tmp_path)
    assert local.returncode == 0, local.stderr
    on_ray = cli(*TINY, "--out", "ray", "--ray", "local", cwd=tmp_path)
    assert on_ray.returncode == 0, on_ray.stderr
    assert "Traceback" not in on_ray.stderr
    expected, found = records(tmp_path / "local"), records(tmp_path / "ray")
    assert sorted(found) == sorted(expected) and len(found) == 4
    for name, record in expected.items():  # bitwise: CPU PPO on CartPole, one torch thread
        del record["wall_time"], found[name]["wall_time"]
        assert found[name] == record, name
    for table in ("eval_returns.csv", "cumulative_returns.csv", "threshold.csv", "equivariance.csv"):
        assert (tmp_path / "ray" / table).read_text() == (tmp_path / "local" / table).read_text(), table

    def summary(folder: str) -> list[str]:  # the wall-time column aside
        lines = (tmp_path / folder / "summary.md").read_text().splitlines()
        return [line.rsplit("|", 2)[0] if line.count("|") == 7 else line for line in lines]

    assert summary("ray") == summary("local")
    run = tmp_path / "ray" / "runs" / "MlpPolicy" / "seed1"
    zoo = run / "zoo" / "ppo" / "CartPole-v1_1"
    assert (run / "log.txt").exists() and (run / "episodes.csv").exists() and (zoo / "evaluations.npz").exists()
    assert (zoo / "CartPole-v1.zip").exists() and not (zoo / "best_model.zip").exists()  # no --ray-keep-models


# ------------------------------------------------------------------------------------------------ interrupts, retries
@pytest.mark.parametrize(
    "signum, to_group, code",
    [(signal.SIGINT, True, 130), (signal.SIGTERM, False, 143)],
    ids=["SIGINT to the process group", "SIGTERM to the driver"],
)
def test_an_interrupt_cancels_every_task_records_nothing_and_leaves_no_run_training(tmp_path, cluster, signum, to_group, code):
    args = ["compare", "--policies", "EquivMlpPolicy", "--seeds", "2", "--timesteps", "50000", "--eval-freq", "5000",
            "--eval-episodes", "1", "--jobs", "2", "--out", "out", "--ray", cluster]  # fmt: skip
    driver = subprocess.Popen(
        [*CLI, *args], cwd=tmp_path, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    running = wait_for_trainers(2, driver)
    workers = [process.parent() for process in running]
    if to_group:
        os.killpg(driver.pid, signum)  # Ctrl-C: the driver's process group (the instance is not in it)
    else:
        driver.send_signal(signum)  # kill PID: the driver alone
    _, stderr = driver.communicate(timeout=60)
    assert driver.returncode == code, stderr
    assert "0 of 2 runs finished; 2 runs stopped and not recorded. Re-run the same command to resume." in stderr
    assert "Traceback" not in stderr
    assert records(tmp_path / "out") == {}
    deadline = time.monotonic() + 30
    while any(p.is_running() and p.status() != "zombie" for p in running + workers):
        assert time.monotonic() < deadline, "a run or its worker went on after the interrupt"
        time.sleep(0.2)
    assert trainers() == []


def test_a_run_whose_worker_is_killed_is_retried_and_the_comparison_completes(tmp_path, cluster):
    args = ["compare", "--policies", "EquivMlpPolicy", "--seeds", "2", "--timesteps", "4096", "--eval-freq", "1024",
            "--eval-episodes", "1", "--jobs", "2", "--out", "out", "--ray", cluster]  # fmt: skip
    driver = subprocess.Popen([*CLI, *args], cwd=tmp_path, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    victim = wait_for_trainers(1, driver)[0]
    worker = victim.parent()
    worker.kill()  # SIGKILL to the Ray worker executing the task
    worker.wait(timeout=30)
    victim.wait(timeout=30)  # the run it started ends with it
    stdout, stderr = driver.communicate(timeout=300)
    assert driver.returncode == 0, stderr
    assert "FAILED" not in stdout
    found = records(tmp_path / "out")
    assert len(found) == 2
    for record in found.values():
        assert record["status"] == "finished" and record["eval_timesteps"] == [1024, 2048, 3072, 4096]


# ------------------------------------------------------------------------------------------------ one-line errors
def test_ray_without_the_extra_names_the_install_in_one_line(tmp_path):
    hide = "import sys\nsys.modules['ray'] = None  # as if not installed\nfrom sb3_equivariant.cli import main\n"
    code = hide + f"main({[*TINY, '--out', 'out', '--ray', 'local']!r})"
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and 'pip install "sb3-equivariant[ray]"' in done.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("address", ["no-port", "127.0.0.1:1"], ids=["malformed", "nothing-listens"])
def test_a_bad_ray_address_is_one_line_and_exit_code_2(tmp_path, address):
    pytest.importorskip("ray")
    start = time.monotonic()
    done = cli(*TINY, "--out", "out", "--ray", address, cwd=tmp_path, timeout=120)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and address in done.stderr and time.monotonic() - start < 60
    assert list(tmp_path.iterdir()) == []


def test_generalize_on_ray_gives_the_local_backends_results(tmp_path, cluster):
    """generalize evaluates the trained models after the runs: they come back from the workers."""
    args = ["generalize", "--algo", "ppo", "--env", "CartPole-v1", "--seeds", "1", "--timesteps", "1000", "--jobs", "2",
            "--coordinate", "2", "--eval-episodes", "2"]  # fmt: skip
    local = cli(*args, "--out", "local", cwd=tmp_path)
    assert local.returncode == 0, local.stderr
    on_ray = cli(*args, "--out", "ray", "--ray", cluster, cwd=tmp_path)
    assert on_ray.returncode == 0, on_ray.stderr
    assert (tmp_path / "ray" / "generalize.csv").read_text() == (tmp_path / "local" / "generalize.csv").read_text()


def test_a_locked_folder_is_refused_before_ray_starts(tmp_path):
    pytest.importorskip("ray")
    from sb3_equivariant.files import FolderLock

    lock = FolderLock(tmp_path / "out", "the results folder").acquire()
    ray_files = tmp_path / "ray-files"  # where a Ray instance the command started would keep its session
    try:
        done = cli(*TINY, "--out", "out", "--ray", "local", cwd=tmp_path, timeout=120, RAY_TMPDIR=str(ray_files))
        assert done.returncode == 2 and done.stderr.count("\n") == 1 and "is in use by process" in done.stderr, done.stderr
        assert not ray_files.exists()  # no Ray instance was started first
    finally:
        lock.release()


def test_sigterm_during_ray_start_up_stops_cleanly_and_leaves_no_ray_process(tmp_path):
    psutil = pytest.importorskip("psutil")
    pytest.importorskip("ray")
    driver = subprocess.Popen(
        [*CLI, *TINY, "--out", "out", "--ray", "local"],
        cwd=tmp_path,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    started = []
    while not started:  # Ray's processes appear: its start-up is under way
        assert time.monotonic() < deadline and driver.poll() is None, "Ray did not start"
        started = [p for p in psutil.Process(driver.pid).children(recursive=True) if "gcs_server" in p.name()]
        time.sleep(0.05)
    ray_processes = psutil.Process(driver.pid).children(recursive=True)
    driver.send_signal(signal.SIGTERM)
    _, stderr = driver.communicate(timeout=60)
    assert driver.returncode == 143, stderr
    assert "stopped by SIGTERM" in stderr and "Traceback" not in stderr, stderr
    deadline = time.monotonic() + 30
    while any(p.is_running() and p.status() != "zombie" for p in ray_processes):
        assert time.monotonic() < deadline, (
            f"Ray processes left running: {[p.name() for p in ray_processes if p.is_running()]}"
        )
        time.sleep(0.2)


POLLING_DRIVER = """
import os, random, signal, sys, threading
from pathlib import Path
from sb3_equivariant.errors import Interrupted, interrupts_raise
from sb3_equivariant.experiments.ray_backend import RayBackend
from sb3_equivariant.experiments.runs import Run, RunKind

spec = RunKind(command=lambda run: ["sleep", "600"], read=dict, incomplete=lambda r: None, progress=lambda r: None, budget=1)
outcomes = []
with RayBackend(sys.argv[1]) as backend:
    job = backend.start(Run("sleeper", 0, Path(sys.argv[2])), spec)
    for trial in range(int(sys.argv[3])):
        timer = threading.Timer(random.uniform(0.001, 0.02), os.kill, (os.getpid(), signal.SIGINT))
        try:
            with interrupts_raise():
                timer.start()
                while job.poll() is None:
                    pass
            outcomes.append("finished")
        except Interrupted:
            outcomes.append("Interrupted")
        except BaseException as error:
            outcomes.append(type(error).__name__)
        timer.join()
    backend.stop([job])
print(" ".join(outcomes))
"""


def test_interrupts_arriving_while_a_task_is_polled_raise_interrupted_every_time(tmp_path, cluster):
    """Polled without pause, a task spends most of its time inside Ray's extension functions, where signals land."""
    done = subprocess.run(
        [sys.executable, "-c", POLLING_DRIVER, cluster, str(tmp_path), "50"],
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    outcomes = done.stdout.split()
    assert outcomes == ["Interrupted"] * 50, sorted(set(outcomes))

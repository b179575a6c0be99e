"""
Tuning on many machines: rl_zoo3's ``-optimize`` workers that share one Optuna study through a storage, here a
``JournalStorage`` file (rl_zoo3 takes a ``--storage`` path ending in ``.log`` as one) written by two processes at once.
"""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow

optuna = pytest.importorskip("optuna")


def test_two_concurrent_workers_on_one_journal_file_fill_one_study(tmp_path):
    storage = tmp_path / "shared" / "optuna.log"
    trials = 2
    command = [sys.executable, "-m", "sb3_equivariant.cli", "train", "--algo", "ppo", "--env", "CartPole-v1", "-n", "1000",
               "-optimize", "--n-trials", str(trials), "--n-jobs", "1", "--storage", str(storage), "--study-name", "shared",
               "--sampler", "random", "--pruner", "none", "--n-evaluations", "1", "--eval-episodes", "1",
               "--no-optim-plots", "--num-threads", "1", "-params", "n_envs:1"]  # fmt: skip
    workers = [
        subprocess.Popen([*command, "-f", f"logs{i}"], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for i in range(2)
    ]
    outputs = [worker.communicate(timeout=600) for worker in workers]
    for worker, (_, stderr) in zip(workers, outputs):
        assert worker.returncode == 0, stderr[-3000:]
    study = optuna.load_study(
        study_name="shared", storage=optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(storage)))
    )
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == len(study.trials) == 2 * trials
    # Optuna logs each trial a process finishes: every trial of the study is one worker's, and each did its share
    finished = [{int(n) for n in re.findall(r"Trial (\d+) finished", out + err)} for out, err in outputs]
    assert [len(f) for f in finished] == [trials, trials]
    assert finished[0] | finished[1] == {t.number for t in study.trials}

"""
What a user meets at the command line and in the repository: input refused before anything is created (arms,
hyperparameters, YAML entries), rl_zoo3's train errors as one line, the summary's words and files, the set-up and test
commands as the README gives them, a Box2D env without Box2D, and a test session that leaves the repository as it was.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from processes import ROOT, cli, one_line_exit_2

from sb3_equivariant.experiments.report import aggregate

TINY = ["compare", "--seeds", "1", "--timesteps", "256", "--eval-freq", "128", "--eval-episodes", "1", "--jobs", "1"]
#: A YAML file of one CartPole-v1 entry, with a misspelt key
TYPO = "CartPole-v1:\n  n_timesteps: 256\n  policy: 'MlpPolicy'\n  n_stepz: 64\n"
#: A YAML file of one CartPole-v1 entry without n_timesteps
NO_BUDGET = "CartPole-v1:\n  policy: 'MlpPolicy'\n  n_steps: 64\n"
#: Each case is a child process of some seconds: beyond the first few, the quick loop leaves them to the full suite
SLOW = pytest.mark.slow


def yaml_files(folder: Path) -> None:
    (folder / "typo.yml").write_text(TYPO)
    (folder / "no_budget.yml").write_text(NO_BUDGET)
    (folder / "broken.yml").write_text("CartPole-v1: [\n")
    (folder / "list.yml").write_text("- CartPole-v1\n")
    (folder / "upper.YML").write_text(TYPO.replace("n_stepz", "n_steps"))


# ------------------------------------------------------------------------------------- compare checks first
def refused(tmp_path: Path, *args: str) -> tuple[Path, subprocess.CompletedProcess]:
    """The command, its ``CONF`` standing for the folder of ``yaml_files``, run in an empty working folder."""
    yaml_files(tmp_path)
    work = tmp_path / "work"
    work.mkdir()
    return work, cli(*(a.replace("CONF", str(tmp_path)) for a in args), cwd=work)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--policies", "MlpPolicy+clock"], "CartPole-v1 has no dt"),
        (["--policies", "EquivMlpPolicy@3x3"], "3 is not a multiple of the order 2"),
        (["--policies", "relaxed=1e300"], "at most 1e+06"),
        (["--hyperparams", "n_stepz:64"], "n_stepz is not a setting of PPO; did you mean n_steps?"),
        (["--conf", "CONF/no_budget.yml"], "has no n_timesteps"),
        pytest.param(["--conf", "CONF/typo.yml"], "n_stepz is not a setting of PPO; did you mean n_steps?", marks=SLOW),
        pytest.param(["--conf", "CONF/broken.yml"], "is not a readable YAML file", marks=SLOW),
        pytest.param(["--conf", "CONF/list.yml"], "is not an rl-zoo YAML file", marks=SLOW),
        pytest.param(["--conf", "CONF/upper.YML"], "only if its name ends in .yml or .yaml", marks=SLOW),
        pytest.param(["--algo", "nosuch", "--conf", "CONF/typo.yml"], "rl_zoo3 has no algorithm 'nosuch'", marks=SLOW),
        pytest.param(["--hyperparams", "policy_kwargs:dict(net_arch=[8]"], "is not a Python expression", marks=SLOW),
    ],
)
def test_compare_refuses_what_would_fail_in_every_run_before_anything_is_created(tmp_path, args, message):
    work, done = refused(tmp_path, *TINY, *args, "--out", "out")
    assert one_line_exit_2(done) and message in done.stderr, done.stderr
    assert not (work / "out").exists() and list(work.iterdir()) == []


def test_the_relaxed_weight_is_bounded_in_the_network_too():
    from sb3_equivariant.nn.relaxed import MAX_RELAXED_WEIGHT, check_relaxed_weight

    assert check_relaxed_weight(MAX_RELAXED_WEIGHT) == MAX_RELAXED_WEIGHT
    with pytest.raises(ValueError, match=r"at most 1e\+06"):
        check_relaxed_weight(1e300)


# ------------------------------------------------------------------------------------------- train: one line
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["-conf", "CONF/typo.yml"], "n_stepz is not a setting of PPO; did you mean n_steps?"),
        pytest.param(["--hyperparams", "n_stepz:64"], "n_stepz is not a setting of PPO; did you mean n_steps?", marks=SLOW),
        pytest.param(["-conf", "CONF/nosuch.yml"], "no YAML file", marks=SLOW),
        pytest.param(["-conf", "CONF/typo.yml", "--env", "Pendulum-v1"], "has no entry for Pendulum-v1", marks=SLOW),
        pytest.param(["--env", "CartPol-v1"], "CartPol-v1 is not a registered env id; did you mean CartPole-v1?", marks=SLOW),
        pytest.param(["-conf", "CONF/no_budget.yml"], "has no n_timesteps", marks=SLOW),
        pytest.param(["-conf", "CONF/no_budget.yml", "-n", "256"], "has no n_timesteps", marks=SLOW),
        pytest.param(["-conf", "CONF/broken.yml"], "is not a readable YAML file", marks=SLOW),
        pytest.param(["-conf", "CONF/upper.YML"], "only if its name ends in .yml or .yaml", marks=SLOW),
        pytest.param(["-i", "nosuch.zip"], "nosuch.zip", marks=SLOW),
        pytest.param(["--hyperparams", "n_steps:(64"], "--hyperparams", marks=SLOW),
        pytest.param(["--no-such-option"], "unrecognized arguments: --no-such-option", marks=SLOW),
        pytest.param(["--hyperparams", "policy:'NoSuchPolicy'"], "NoSuchPolicy", marks=SLOW),
    ],
)
def test_train_says_a_user_error_in_one_line_and_creates_nothing(tmp_path, args, message):
    work, done = refused(tmp_path, "train", "--algo", "ppo", *args, "-f", "logs")
    assert one_line_exit_2(done) and message in done.stderr, done.stderr
    assert list(work.iterdir()) == []


@pytest.mark.parametrize(
    ("args", "message"),
    [(["--name", "x"], "(namespace/)name-vN"), (["--name", "test/x-v0", "--conf", "CONF/broken.yml"], "not a readable YAML")],
)
def test_collect_refuses_a_malformed_name_or_yaml_file_in_one_line(tmp_path, args, message):
    yaml_files(tmp_path)
    args = [a.replace("CONF", str(tmp_path)) for a in args]
    done = cli("collect", "--env", "CartPole-v1", "--algo", "ppo", "--quality", "expert", "--episodes", "2", *args,
               cwd=tmp_path)  # fmt: skip
    assert one_line_exit_2(done) and message in done.stderr, done.stderr


# ------------------------------------------------------------------------------------------------ the summary
def finished(arm: str, seed: int) -> dict:
    return {
        "arm": arm,
        "seed": seed,
        "status": "finished",
        "eval_timesteps": [100, 200],
        "eval_returns": [float(seed), 2.0 + seed],
        "episodes": {"timestep": [50.0, 150.0], "cumulative_return": [1.0, 1.5]},
        "equivariance": {"timestep": [100.0, 200.0], "policy": [1e-8, 1e-8]},
        "timesteps": 200,
        "wall_time": 1.0,
    }


def test_the_summary_says_its_words_and_lists_its_files(tmp_path):
    results = [finished(arm, seed) for arm in ("a", "b") for seed in range(3)]
    summary = aggregate(results, ["a", "b"], tmp_path, title="t", threshold=2.0, budget=200, failures=[])
    assert summary.count("interquartile mean (IQM)") == 1
    assert "cumulative average return: the mean return of all training episodes so far" in summary.lower()
    files = summary.split("## Files")[-1]
    assert "## Files" in summary and summary.rstrip().endswith(files.rstrip())
    written = sorted(p.name for p in tmp_path.iterdir())
    assert written and all(f"`{name}`" in files or f"`{Path(name).stem}`" in files for name in written), (written, files)


# ------------------------------------------------------------------------------------- set-up and test commands
def recipe(target: str) -> list[str]:
    """The lines of a Makefile rule's recipe."""
    lines = (ROOT / "Makefile").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"{target}:"))
    found = []
    for line in lines[start + 1 :]:
        if not line.startswith("\t"):
            break
        found.append(line.strip())
    return found


def test_set_up_says_what_it_does_and_the_readme_how_to_get_the_cpu_build():
    steps = recipe("$(VENV)/.installed")
    for i, line in enumerate(steps):
        if not line.startswith("@echo"):
            assert i > 0 and steps[i - 1].startswith("@echo"), f"no word before {line!r}"
    readme = (ROOT / "README.md").read_text()
    assert "--index-url https://download.pytorch.org/whl/cpu" in readme
    assert "CUDA build" in readme


def test_the_test_commands_show_why_tests_skip(tmp_path):
    """The README's and the Makefile's command, ``pytest -q`` with the repository's settings, names every skip."""
    (tmp_path / "test_skips.py").write_text("import pytest\n\ndef test_x():\n    pytest.skip('no browser here')\n")
    assert "$(PY) -m pytest -q" in recipe("test")[0] and "$(PY) -m pytest -q" in recipe("test-fast")[0]
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-c", str(ROOT / "pyproject.toml"), "--rootdir", str(tmp_path),
         "-p", "no:cacheprovider", str(tmp_path / "test_skips.py")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert "SKIPPED" in done.stdout and "no browser here" in done.stdout, done.stdout
    assert "chromium-driver" in (ROOT / "README.md").read_text()


# ----------------------------------------------------------------------------------------------- Box2D missing
def test_a_box2d_env_without_box2d_names_the_extra(tmp_path):
    code = (
        "import sys\nsys.modules['Box2D'] = None  # as if not installed\n"
        "import sb3_equivariant\nfrom stable_baselines3 import PPO\nPPO('EquivMlpPolicy', 'LunarLander-v3')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode != 0
    last = done.stderr.strip().splitlines()[-1]
    assert 'pip install "sb3-equivariant[box2d]"' in last and "swig" not in done.stderr, done.stderr


def test_compare_on_a_box2d_env_without_box2d_is_one_line(tmp_path):
    code = (
        "import sys\nsys.modules['Box2D'] = None  # as if not installed\n"
        "from sb3_equivariant.cli import main\n"
        f"main({[*TINY, '--env', 'LunarLander-v3', '--out', 'out']!r})\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert one_line_exit_2(done) and 'pip install "sb3-equivariant[box2d]"' in done.stderr, done.stderr
    assert "swig" not in done.stderr and not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------------- the repository untouched
def test_the_session_check_sees_a_new_file_in_the_repository_root(tmp_path):
    import conftest

    (tmp_path / "kept").write_text("")
    before = conftest.root_listing(tmp_path)
    (tmp_path / "MUJOCO_LOG.TXT").write_text("")
    (tmp_path / "build").mkdir()
    assert conftest.new_entries(before, conftest.root_listing(tmp_path)) == ["MUJOCO_LOG.TXT", "build"]

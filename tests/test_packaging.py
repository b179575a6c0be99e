"""
The package as a user installs it: a wheel with its YAML files, used from outside the repository; a core that needs
no extra; numpy-only groups; the policies registered whatever the import order; a command line with rl_zoo3's
spellings, every option documented with its default, and a one-line error for a missing extra.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from sb3_equivariant.cli import build_parser
from sb3_equivariant.extras import EXTRAS

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent


def python(code: str, cwd: Path | None = None, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


# ------------------------------------------------------------------------------------------------ layering
def test_groups_need_neither_torch_nor_sb3():
    done = python(
        "import sys\n"
        "from sb3_equivariant.groups import check_symmetry, get_group\n"
        "print(check_symmetry('CartPole-v1', get_group('CartPole-v1'), n_states=5).verdict)\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'torch', 'stable_baselines3', 'sb3_contrib', 'scipy'}))"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["exact", "[]"]


@pytest.mark.parametrize(
    "imports",
    [
        "import sb3_equivariant\nfrom stable_baselines3 import PPO, SAC\nfrom sb3_contrib import TQC",
        "import sb3_equivariant\nfrom sb3_contrib import TQC\nfrom stable_baselines3 import PPO, SAC",
        "from stable_baselines3 import PPO, SAC\nimport sb3_equivariant\nfrom sb3_contrib import TQC",
        "from sb3_contrib import TQC\nfrom stable_baselines3 import PPO, SAC\nimport sb3_equivariant",
    ],
    ids=["ours-sb3-contrib", "ours-contrib-sb3", "sb3-ours-contrib", "contrib-sb3-ours"],
)
def test_import_sb3_equivariant_registers_the_policy_in_any_order(imports):
    done = python(
        f"{imports}\n"
        "print(type(PPO('EquivMlpPolicy', 'CartPole-v1').policy).__name__)\n"
        "print(type(SAC('EquivMlpPolicy', 'InvertedPendulum-v5').policy).__name__)\n"
        "print(type(TQC('EquivMlpPolicy', 'InvertedPendulum-v5').policy).__name__)"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["EquivActorCriticPolicy", "EquivSACPolicy", "EquivTQCPolicy"]


@pytest.mark.parametrize(
    ("command", "module", "extra"),
    [("compare", "rl_zoo3", "zoo"), ("dt-eval", "minari", "offline"), ("dt-compare", "scipy", "plots")],
)
def test_a_command_whose_extra_is_missing_names_the_install_in_one_line(tmp_path, command, module, extra):
    hide = f"import sys\nsys.modules[{module!r}] = None  # as if not installed\nfrom sb3_equivariant.cli import main\n"
    args = {"compare": [], "dt-eval": ["--checkpoint", __file__], "dt-compare": ["--dataset", "test/x-v0"]}[command]
    done = python(hide + f"main({[command, *args]!r})", cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and f'pip install "sb3-equivariant[{extra}]"' in done.stderr
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------------------ command line
def subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {name: p for name, p in action.choices.items() if name != "train"}


@pytest.mark.parametrize("name", list(subcommands()))
def test_every_option_has_help_and_its_default_shows(name):
    parser = subcommands()[name]
    text = parser.format_help()
    for action in parser._actions:
        assert action.help, f"{name} {action.option_strings} has no help"
        if action.nargs != 0 and action.default not in (None, argparse.SUPPRESS) and not action.required:
            default = ",".join(action.default) if isinstance(action.default, list) else action.default
            assert f"(default: {default})" in " ".join(text.split()), f"{name} {action.option_strings}"
    assert "``" not in text


def test_rl_zoo3_spellings_and_a_first_seed():
    parser = build_parser()
    args = parser.parse_args(["compare", "-n", "1000", "-conf", __file__, "-f", "out", "-params", "n_envs:4", "--seed", "3"])
    assert (args.timesteps, args.conf, args.out, args.seed) == (1000, Path(__file__), Path("out"), 3)
    assert args.hyperparams == ["n_envs:4"]
    args = parser.parse_args(["compare", "--n-timesteps", "2e3", "--conf-file", __file__, "--log-folder", "o"])
    assert (args.timesteps, args.out) == (2000, Path("o"))
    args = parser.parse_args(["dt-train", "--dataset", "d", "--eval-freq", "5", "--eval-episodes", "2", "-f", "o"])
    assert (args.eval_freq, args.eval_episodes, args.out) == (5, 2, Path("o"))


# ------------------------------------------------------------------------------------------------ the wheel
@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel, built from a copy of the repository: a build in the repository leaves build/ in it."""
    folder = tmp_path_factory.mktemp("wheel")
    source = tmp_path_factory.mktemp("source") / "sb3-equivariant"
    generated = (".git", ".venv", "build", "*.egg-info", "__pycache__", ".*_cache", "_build", "results", "MUJOCO_LOG.TXT")
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(*generated))
    built = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(folder), str(source)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert built.returncode == 0, built.stderr[-3000:]
    return next(folder.glob("sb3_equivariant-*.whl"))


def test_the_wheel_holds_the_yaml_files_and_no_tests_or_results(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    shipped = {Path(n).name for n in names if n.startswith("sb3_equivariant/hyperparams/") and n.endswith(".yml")}
    assert shipped == {p.name for p in (ROOT / "hyperparams").glob("*.yml")}
    assert not [n for n in names if n.split("/")[0] in ("tests", "docs", "benchmarks", "results", "examples")]
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)


def test_the_core_metadata_lists_no_extra_package(wheel):
    archive = zipfile.ZipFile(wheel)
    metadata = archive.read(next(n for n in archive.namelist() if n.endswith(".dist-info/METADATA"))).decode()
    requires = [line.split(":", 1)[1].strip() for line in metadata.splitlines() if line.startswith("Requires-Dist:")]
    core = {re.split(r"[\[<>=!~; ]", r)[0].lower() for r in requires if "extra ==" not in r}
    assert core == {"stable-baselines3", "sb3-contrib", "gymnasium", "torch", "numpy", "pyyaml", "tensorboard"}
    assert "License-Expression: MIT" in metadata
    extras = {line.split(":", 1)[1].strip() for line in metadata.splitlines() if line.startswith("Provides-Extra:")}
    assert set(EXTRAS) | {"all", "test", "docs"} == extras  # docs and test: for working on the package


def test_the_installed_wheel_works_from_outside_the_repository(wheel, tmp_path):
    target = tmp_path / "site"
    done = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), str(wheel)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    work = tmp_path / "work"
    work.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target), "MINARI_DATASETS_PATH": str(tmp_path / "minari")}
    cli = [str(target / "bin" / "sb3-equivariant")]
    where = python("import sb3_equivariant as s; print(s.__file__)", cwd=work, env=env)
    assert where.stdout.strip().startswith(str(target)), where

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([*cli, *args], cwd=work, env=env, capture_output=True, text=True, timeout=600)

    version = run("--version")
    assert version.returncode == 0 and version.stdout.strip() == "sb3-equivariant 0.1.0"
    compared = run("compare", "--seeds", "1", "-n", "1024", "--eval-freq", "512", "--eval-episodes", "1", "-f", "cmp")
    assert compared.returncode == 0, compared.stderr
    assert "EquivMlpPolicy / MlpPolicy" in (work / "cmp" / "summary.md").read_text()
    dataset = python(
        "from sb3_equivariant.offline.collect import record, write_dataset\n"
        "act = lambda obs: int(obs[2] + 0.5 * obs[3] > 0)\n"
        "write_dataset('test/wheel-v0', record('CartPole-v1', act, 3, seed=0), 'CartPole-v1', algorithm_name='scripted',"
        " ref_min_score=20.0, ref_max_score=500.0, author='t', description='t')",
        cwd=work,
        env=env,
    )
    assert dataset.returncode == 0, dataset.stderr
    trained = run("dt-train", "--dataset", "test/wheel-v0", "--steps", "20", "--eval-freq", "10", "--eval-episodes", "1",
                  "--hidden", "16", "--n-layers", "1", "--batch-size", "4", "-f", "dt")  # fmt: skip
    assert trained.returncode == 0, trained.stderr
    assert (work / "dt" / "result.json").exists() and (work / "dt" / "model.pt").exists()
    assert not (work / "hyperparams").exists()

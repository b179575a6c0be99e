"""
What every test module shares. The helper modules beside it are imported by name: ``processes`` (the command line in
real child processes, the records a comparison leaves, the processes it starts), ``policy_checks`` (exactness of
actor-critic models, one small model per algorithm), ``groups_zoo`` (groups with assorted representations),
``cartpole_runs`` (a short PPO training) and ``point_mass`` (a planar env whose actions rotate). Tests marked ``slow``
train or run the command line for many seconds (``pytest -m "not slow"`` skips them); ``ray`` tests start a Ray
instance on 127.0.0.1. The tests run in a scratch folder (MuJoCo writes MUJOCO_LOG.TXT into the working folder on a
warning), and the session fails if the repository's root gains an entry. Torch runs one thread, in the tests'
process and in the processes they start: the networks are small, and two threads per process on a busy machine (a
command-line test's child beside the test process) spend most of their time waiting for each other.
"""

import os
from pathlib import Path

import pytest
import torch as th

for _variable in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")
th.set_num_threads(1)

ROOT = Path(__file__).resolve().parent.parent
#: What the root may gain from the tools themselves (pytest's cache, bytecode)
TOOLS = {".pytest_cache", "__pycache__"}


def root_listing(root: Path) -> set[str]:
    """The names of the entries of a folder."""
    return {p.name for p in root.iterdir()}


def new_entries(before: set[str], after: set[str]) -> list[str]:
    """The entries a folder gained, less the tools' own."""
    return sorted(after - before - TOOLS)


@pytest.fixture(scope="session", autouse=True)
def datasets_root(tmp_path_factory):
    """Every Minari dataset a test writes, or a process it starts, goes into one scratch root, never the user's."""
    root = tmp_path_factory.mktemp("minari")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MINARI_DATASETS_PATH", str(root))
        yield root


@pytest.fixture(scope="session", autouse=True)
def repository_untouched(tmp_path_factory):
    """Every test runs in a scratch working folder; at the end, the repository's root has gained nothing."""
    before = root_listing(ROOT)
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(tmp_path_factory.mktemp("cwd"))
        yield
    gained = new_entries(before, root_listing(ROOT))
    if gained:
        pytest.fail(f"the tests left {', '.join(gained)} in the repository {ROOT}: write into tmp_path only")

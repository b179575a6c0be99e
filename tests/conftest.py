"""
What every test module shares. The helper modules beside it are imported by name: ``processes`` (the command line in
real child processes, the records a comparison leaves, the processes it starts), ``policy_checks`` (exactness of
actor-critic models, one small model per algorithm), ``groups_zoo`` (groups with assorted representations),
``cartpole_runs`` (a short PPO training) and ``point_mass`` (a planar env whose actions rotate). Tests marked ``slow``
train or run the command line for many seconds (``pytest -m "not slow"`` skips them); ``ray`` tests start a Ray
instance on 127.0.0.1.
"""

import pytest


@pytest.fixture(scope="session", autouse=True)
def datasets_root(tmp_path_factory):
    """Every Minari dataset a test writes, or a process it starts, goes into one scratch root, never the user's."""
    root = tmp_path_factory.mktemp("minari")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MINARI_DATASETS_PATH", str(root))
        yield root

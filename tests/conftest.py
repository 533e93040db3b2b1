import os

import numpy as np
import pytest
import torch as th

# Small networks on a 2-core CPU: one thread is several times faster than two (docs/performance.md).
th.set_num_threads(1)
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(autouse=True)
def _seed_everything():
    th.manual_seed(0)
    np.random.seed(0)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """
    Keep each test module on one pytest-xdist worker (``--dist loadgroup``): module fixtures are built once and the
    tests of test_resume.py build on each other. The modules that share the session's tiny zoo runs (``zoo_logs``, a
    few minutes to build) form one group, so that only one worker builds them.
    """
    modules_with_zoo_runs = {item.path for item in items if "zoo_logs" in getattr(item, "fixturenames", ())}
    for item in items:
        item.add_marker(pytest.mark.xdist_group("zoo_logs" if item.path in modules_with_zoo_runs else str(item.path)))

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

import os
import warnings

import pytest
import torch as th

warnings.filterwarnings("ignore", category=DeprecationWarning)

if "PYTEST_XDIST_WORKER" in os.environ:  # pytest -n N: one torch thread per worker, or N workers fight for the cores
    th.set_num_threads(1)


@pytest.fixture(autouse=True)
def _seed():
    th.manual_seed(0)
    yield

import warnings

import pytest
import torch as th

warnings.filterwarnings("ignore", category=DeprecationWarning)


@pytest.fixture(autouse=True)
def _seed():
    th.manual_seed(0)
    yield

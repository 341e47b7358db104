"""Fixtures for the model tests (tiny backbones, CPU).

Torch runs single-threaded here: on the shared 2-core machine two spinning threads per process
make these small models several times slower, not faster.
"""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)

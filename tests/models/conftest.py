"""Fixtures for the model tests (tiny backbones, CPU).

Torch runs single-threaded here: on the shared 2-core machine two spinning threads per process
make these small models several times slower, not faster.
"""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True, scope="module")
def _one_thread(one_torch_thread):
    """Every module here runs torch single-threaded (``one_torch_thread``, tests/conftest.py)."""

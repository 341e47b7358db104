"""Grounding test fixtures (the tiny backbone fixtures live in tests/conftest.py).

Torch runs single-threaded here, as in tests/models/vlm: on the shared 2-core machine two spinning
threads per process make these small models several times slower, not faster.
"""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True, scope="module")
def _one_thread(one_torch_thread):
    """Every module here runs torch single-threaded (``one_torch_thread``, tests/conftest.py)."""


@pytest.fixture
def make_planning_batch():
    """``make_planning_batch(b=2)`` -> a VLM planner batch: depth metres [B,1,72,128], goals [B,3] (base frame)."""

    def make(b: int = 2, seed: int = 0) -> dict:

        g = torch.Generator().manual_seed(seed)
        depth = torch.rand(b, 1, 72, 128, generator=g) * 9.5
        goal = torch.stack([torch.linspace(2.0, 8.0, b), torch.linspace(-1.5, 1.5, b), torch.zeros(b)], dim=1)
        return {"depth": depth, "goal": goal}

    return make

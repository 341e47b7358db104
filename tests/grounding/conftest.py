"""Grounding test fixtures (the tiny backbone fixtures live in tests/conftest.py)."""

from __future__ import annotations

import pytest


@pytest.fixture
def make_planning_batch():
    """``make_planning_batch(b=2)`` -> a VLM planner batch: depth metres [B,1,72,128], goals [B,3] (base frame)."""

    def make(b: int = 2, seed: int = 0) -> dict:
        import torch

        g = torch.Generator().manual_seed(seed)
        depth = torch.rand(b, 1, 72, 128, generator=g) * 9.5
        goal = torch.stack([torch.linspace(2.0, 8.0, b), torch.linspace(-1.5, 1.5, b), torch.zeros(b)], dim=1)
        return {"depth": depth, "goal": goal}

    return make

"""Fixtures for the VLM planner tests (tiny backbone, CPU).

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


def _make_batch(b: int = 2, h: int = 72, w: int = 128, seed: int = 0, rgb: bool = False) -> dict:
    """A planner batch: depth metres [B,1,H,W] (some zeros = no return), goals in the base frame."""
    g = torch.Generator().manual_seed(seed)
    depth = (
        torch.rand(b, 1, h, w, generator=g) * 9.5
    )  # <= max_depth (the data pipeline zeroes farther returns)
    depth[:, :, :4] = 0.0
    goal = torch.stack([torch.linspace(2.0, 8.0, b), torch.linspace(-1.5, 1.5, b), torch.zeros(b)], dim=1)
    batch = {"depth": depth, "goal": goal}
    if rgb:
        batch["rgb"] = torch.rand(b, 3, h, w, generator=g)
    return batch


@pytest.fixture
def make_batch():
    """``make_batch(b=2, h=72, w=128, seed=0, rgb=False)`` -> planner batch dict."""
    return _make_batch


@pytest.fixture(scope="module")
def tiny_planner():
    from dearllava.models.vlm.planner import VLMPlanner, VLMPlannerConfig

    torch.manual_seed(0)
    return VLMPlanner(VLMPlannerConfig(backbone="tiny"))

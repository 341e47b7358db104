"""Fixtures for the VLM planner tests (tiny backbone, CPU; one torch thread: ../conftest.py)."""

from __future__ import annotations

import pytest
import torch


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

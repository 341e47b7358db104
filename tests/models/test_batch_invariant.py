"""The CPU batch-invariant mode: row i of a batched pass equals the pass on row i alone, bit for bit."""

import torch
from torch import nn

from dearllava.models.batch_invariant import batch_invariant


def _rows(module, x):
    return torch.cat([module(x[i : i + 1]) for i in range(len(x))])


def test_linear_and_small_conv_are_row_invariant_inside_the_mode():
    torch.manual_seed(0)
    linear = nn.Linear(3072, 1024)
    conv = nn.Conv2d(512, 256, 3)  # PlannerNet decoder's conv2 on a 4 x 8 map
    score = nn.Linear(128, 1)  # attention-pooling score over a sequence
    x, m, seq = torch.randn(8, 3072), torch.randn(8, 512, 4, 8), torch.randn(3, 321, 128)
    with torch.no_grad():
        with batch_invariant():
            assert torch.equal(linear(x), _rows(linear, x))
            assert torch.equal(conv(m), _rows(conv, m))
            assert torch.equal(score(seq), _rows(score, seq))
        one = linear(x[:1])
        with batch_invariant():
            assert torch.equal(linear(x[:1]), one)  # one row: untouched


def test_plannernet_batched_plan_equals_single_plans():
    import numpy as np

    from dearllava.models.inference import ModulePlanner
    from dearllava.models.plannernet import PlannerNet, PlannerNetConfig

    torch.manual_seed(0)
    planner = ModulePlanner(PlannerNet(PlannerNetConfig(image_size=(144, 256))))
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 9.0, (5, 90, 160)).astype(np.float32)
    goal = np.stack([rng.uniform(1, 8, 5), rng.uniform(-3, 3, 5), np.zeros(5)], axis=1).astype(np.float32)
    singles = [planner.plan(depth[i], goal[i]) for i in range(5)]
    with batch_invariant():
        batched = planner.plan(depth, goal)
    for i, s in enumerate(singles):
        np.testing.assert_array_equal(batched.trajectory[i], s.trajectory[0])
        np.testing.assert_array_equal(batched.fear[i], s.fear[0])

"""Trajectory head: pooling with padding masked, sizes, float32."""

from __future__ import annotations

import pytest
import torch

from dearllava.errors import ConfigError
from dearllava.models.vlm.head import AttentionPooling, HeadConfig, MeanPooling, TrajectoryHead


def test_paper_head_size_at_4096():
    head = TrajectoryHead(HeadConfig(hidden=4096))
    n = sum(p.numel() for p in head.parameters())
    assert n == 4_863_249
    assert abs(n - 4.9e6) / 4.9e6 < 0.05
    # mean pooling has no parameters: 4097 fewer
    assert (
        sum(p.numel() for p in TrajectoryHead(HeadConfig(hidden=4096, pooling="mean")).parameters())
        == n - 4097
    )


@pytest.mark.parametrize("pool", [AttentionPooling(16), MeanPooling()])
def test_padding_is_ignored(pool):
    torch.manual_seed(0)
    if isinstance(pool, AttentionPooling):
        torch.nn.init.normal_(pool.score.weight)
    h = torch.randn(2, 6, 16)
    mask = torch.tensor([[1, 1, 1, 1, 0, 0], [1, 1, 1, 1, 1, 1]])
    a = pool(h, mask)
    h2 = h.clone()
    h2[0, 4:] = 1e3  # garbage in the padded positions of sample 0
    b = pool(h2, mask)
    assert torch.allclose(a, b)
    if isinstance(pool, MeanPooling):
        assert torch.allclose(a[0], h[0, :4].mean(0))


def test_head_outputs_float32_for_bf16_states():
    head = TrajectoryHead(HeadConfig(hidden=32, num_keypoints=5))
    kp, fear = head(torch.randn(3, 7, 32, dtype=torch.bfloat16), torch.ones(3, 7))
    assert kp.shape == (3, 5, 3) and kp.dtype == torch.float32
    assert fear.shape == (3,) and bool(((fear > 0) & (fear < 1)).all())


def test_bad_pooling():
    with pytest.raises(ConfigError):
        HeadConfig(hidden=8, pooling="max")


def test_straight_residual_head_starts_on_the_straight_line_and_reads_the_goal():
    torch.manual_seed(0)
    head = TrajectoryHead(HeadConfig(hidden=16, keypoints="straight_residual", goal_skip=True))
    assert head.fc1.in_features == 16 + 3
    h, mask = torch.randn(2, 5, 16), torch.ones(2, 5)
    goal = torch.tensor([[6.0, -2.0, 0.0], [-3.0, 4.0, 0.5]])
    kp, fear = head(h, mask, goal)
    expected = torch.tensor([0.2, 0.4, 0.6, 0.8, 1.0])[None, :, None] * goal[:, None, :]
    assert torch.allclose(kp, expected)  # untrained: evenly spaced on the line to the goal
    assert fear.shape == (2,)
    # the goal reaches fc1 directly: once fc3 is non-zero, the same hidden states with two goals give
    # different offsets from the straight line
    torch.nn.init.normal_(head.fc3.weight)
    goals = torch.tensor([[1.0, 0.0, 0.0], [1.0, 3.0, 0.0]])
    a, _ = head(h[:1].expand(2, -1, -1), mask, goals)
    offsets = a - torch.tensor([0.2, 0.4, 0.6, 0.8, 1.0])[None, :, None] * goals[:, None, :]
    assert (offsets[0] - offsets[1]).abs().max() > 1e-3
    with pytest.raises(ConfigError, match="needs the goal"):
        head(h, mask)
    with pytest.raises(ConfigError, match="keypoints must be"):
        HeadConfig(hidden=16, keypoints="polar")


def test_paper_head_ignores_the_goal_argument():
    torch.manual_seed(0)
    head = TrajectoryHead(HeadConfig(hidden=16))
    h, mask = torch.randn(2, 5, 16), torch.ones(2, 5)
    a, _ = head(h, mask)
    b, _ = head(h, mask, torch.randn(2, 3))
    assert torch.equal(a, b)


def test_multi_query_pooling_concatenates_distinct_pooled_vectors():
    torch.manual_seed(0)
    pool = AttentionPooling(16, queries=4)
    h = torch.randn(2, 6, 16)
    mask = torch.tensor([[1, 1, 1, 1, 0, 0], [1, 1, 1, 1, 1, 1]])
    out = pool(h, mask)
    assert out.shape == (2, 4 * 16)
    parts = out.view(2, 4, 16)
    assert torch.allclose(parts[0, 0], h[0, :4].mean(0), atol=1e-6)  # query 0 starts as the masked mean
    assert (parts[:, 1] - parts[:, 2]).abs().max() > 1e-3  # the other queries differ from each other
    h2 = h.clone()
    h2[0, 4:] = 1e3
    assert torch.allclose(pool(h2, mask), out)  # padding ignored by every query
    # anchoring moves query 0 only
    before = pool.score.weight[1:].clone()
    pool.anchor(h[1], index=2, weight=0.5)
    assert float(torch.softmax(pool.score(h[1]).detach()[:, 0], 0)[2]) == pytest.approx(0.5, abs=1e-3)
    assert torch.equal(pool.score.weight[1:], before)
    head = TrajectoryHead(HeadConfig(hidden=16, pool_queries=4, goal_skip=True, keypoints="straight_residual"))
    assert head.fc1.in_features == 4 * 16 + 3
    kp, _ = head(h, mask, torch.randn(2, 3))
    assert kp.shape == (2, 5, 3)
    with pytest.raises(ConfigError, match="pool_queries"):
        HeadConfig(hidden=16, pooling="mean", pool_queries=4)
    with pytest.raises(ConfigError, match="pool_queries"):
        HeadConfig(hidden=16, pool_queries=0)

import pytest

from dearllava.errors import ConfigError
from dearllava.eval.metrics import episode_spl, spl, summarize


def test_spl_arithmetic():
    assert episode_spl(True, 10.0, 12.5) == pytest.approx(0.8)
    assert episode_spl(True, 10.0, 9.0) == 1.0  # shorter driven path (success radius) caps at 1
    assert episode_spl(False, 10.0, 10.0) == 0.0
    # mean over episodes: (1 * 4/5 + 0 + 1 * 6/6) / 3
    assert spl([True, False, True], [4.0, 5.0, 6.0], [5.0, 1.0, 6.0]) == pytest.approx((0.8 + 0.0 + 1.0) / 3)


def test_spl_rejects_bad_lengths():
    with pytest.raises(ConfigError):
        episode_spl(True, 0.0, 1.0)
    with pytest.raises(ConfigError):
        episode_spl(True, 5.0, float("nan"))
    with pytest.raises(ValueError):
        spl([True], [1.0, 2.0], [1.0])


def test_summary_rates():
    eps = [
        {"spl": 0.9, "success": True, "reason": "success", "shortest_m": 10, "driven_m": 11, "latency_mean_s": 0.01, "num_plans": 10},
        {"spl": 0.0, "success": False, "reason": "collision", "shortest_m": 5, "driven_m": 2, "latency_mean_s": 0.03, "num_plans": 5},
        {"spl": 0.0, "success": False, "reason": "fear_stop", "shortest_m": 5, "driven_m": 0, "latency_mean_s": 0.02, "num_plans": 1},
        {"spl": 0.0, "success": False, "reason": "planner_error", "shortest_m": 5, "driven_m": 0, "latency_mean_s": 0.0, "num_plans": 1},
    ]
    s = summarize(eps)
    assert s["spl"] == pytest.approx(0.225)
    assert s["success_rate"] == 0.25 and s["collision_rate"] == 0.25 and s["fear_stop_rate"] == 0.25
    assert s["planner_error_rate"] == 0.25
    assert s["path_ratio"] == pytest.approx(1.1)
    assert s["latency_mean_s"] == pytest.approx((0.1 + 0.15 + 0.02) / 17)

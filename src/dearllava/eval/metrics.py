"""Success weighted by Path Length (Anderson et al. 2018) and episode summaries.

``SPL_i = S_i * p_i / max(p_i, l_i)`` with ``S_i`` in {0, 1} the success flag, ``p_i`` the geodesic
shortest-path length and ``l_i`` the driven length (both metres); SPL is the mean over episodes.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np

from dearllava.errors import ConfigError


def episode_spl(success: bool, shortest: float, driven: float) -> float:
    """``S * p / max(p, l)`` for one episode (``shortest`` p and ``driven`` l in metres).

    Raises:
        ConfigError: ``shortest`` is not a positive finite number or ``driven`` is negative/non-finite.
    """
    if not (math.isfinite(shortest) and shortest > 0):
        raise ConfigError(f"SPL: shortest path length must be positive and finite, got {shortest!r}")
    if not (math.isfinite(driven) and driven >= 0):
        raise ConfigError(f"SPL: driven length must be finite and >= 0, got {driven!r}")
    if not success:
        return 0.0
    return float(shortest / max(shortest, driven))


def spl(successes: Iterable[bool], shortest: Iterable[float], driven: Iterable[float]) -> float:
    """Mean SPL over episodes (NaN for no episodes)."""
    values = [episode_spl(bool(s), float(p), float(l)) for s, p, l in zip(successes, shortest, driven, strict=True)]
    return float(np.mean(values)) if values else float("nan")


def summarize(episodes: list[Mapping]) -> dict:
    """Aggregate per-episode result dicts (keys ``spl``, ``success``, ``reason``, ``shortest_m``,
    ``driven_m``, ``latency_mean_s``, ``num_plans``) into one summary dict.

    Returns keys: ``episodes``, ``spl``, ``success_rate``, ``collision_rate``, ``fear_stop_rate``,
    ``invalid_plan_rate``, ``planner_error_rate``, ``timeout_rate``, ``path_ratio`` (mean driven /
    shortest over successful episodes), ``latency_mean_s`` (mean over planner calls) and
    ``latency_p95_s`` (of per-episode means).
    """
    n = len(episodes)
    if n == 0:
        return {"episodes": 0, "spl": float("nan"), "success_rate": float("nan")}

    def rate(reason: str) -> float:
        return sum(1 for e in episodes if e["reason"] == reason) / n

    ratios = [e["driven_m"] / e["shortest_m"] for e in episodes if e["success"]]
    calls = sum(int(e.get("num_plans", 0)) for e in episodes)
    latency_total = sum(float(e.get("latency_mean_s", 0.0)) * int(e.get("num_plans", 0)) for e in episodes)
    per_episode_latency = [float(e["latency_mean_s"]) for e in episodes if e.get("num_plans", 0)]
    return {
        "episodes": n,
        "spl": float(np.mean([e["spl"] for e in episodes])),
        "success_rate": sum(1 for e in episodes if e["success"]) / n,
        "collision_rate": rate("collision"),
        "fear_stop_rate": rate("fear_stop"),
        "invalid_plan_rate": rate("invalid_plan"),
        "planner_error_rate": rate("planner_error"),
        "timeout_rate": rate("timeout"),
        "path_ratio": float(np.mean(ratios)) if ratios else float("nan"),
        "latency_mean_s": latency_total / calls if calls else float("nan"),
        "latency_p95_s": float(np.percentile(per_episode_latency, 95)) if per_episode_latency else float("nan"),
    }

"""Evaluation reports: ``results.json``, ``results.md``, bird's-eye PNGs and an optional GIF.

All plots are in the world frame (metres, x right, y up).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from dearllava.eval.metrics import summarize

# Per-episode keys copied into results.json (paths stay in episodes.jsonl).
EPISODE_KEYS = (
    "index", "start", "goal", "success", "reason", "message", "spl", "shortest_m", "driven_m", "path_ratio",
    "collision", "fear_stop", "time_s", "num_plans", "latency_mean_s", "latency_max_s", "fear_max", "wall_s",
)


def _clean(x):
    """JSON-safe: NaN/inf -> None."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def results_dict(run) -> dict:
    """The content of ``results.json`` for an :class:`~dearllava.eval.runner.EvalRun`."""
    all_eps = [r for recs in run.records.values() for r in recs]
    scenarios = {}
    for p in run.prepared:
        recs = run.records[p.scenario.name]
        scenarios[p.scenario.name] = {
            "world": p.scenario.world,
            "summary": summarize(recs),
            "episodes": [{k: r.get(k) for k in EPISODE_KEYS} for r in recs],
        }
    return _clean({
        "format": "dearllava-eval-results/1",
        "planner": run.planner,
        "robot": run.robot.kind,
        "summary": summarize(all_eps),
        "scenarios": scenarios,
    })


def _fmt(v, pct=False, digits=3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{100 * v:.1f}%" if pct else f"{v:.{digits}f}"


def results_markdown(results: dict) -> str:
    """Markdown table: one row per scenario plus the overall row."""
    lines = [
        f"# Evaluation: planner `{results['planner']}`, robot `{results['robot']}`",
        "",
        "| scenario | episodes | SPL | success | collision | fear stop | invalid / error | timeout | path ratio | latency (ms) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    rows = [(name, s["summary"]) for name, s in results["scenarios"].items()] + [("**all**", results["summary"])]
    for name, s in rows:
        lat = s.get("latency_mean_s")
        lines.append(
            f"| {name} | {s['episodes']} | {_fmt(s['spl'])} | {_fmt(s['success_rate'], True)} | "
            f"{_fmt(s['collision_rate'], True)} | {_fmt(s['fear_stop_rate'], True)} | "
            f"{_fmt((s.get('invalid_plan_rate') or 0) + (s.get('planner_error_rate') or 0), True)} | "
            f"{_fmt(s['timeout_rate'], True)} | {_fmt(s['path_ratio'])} | "
            f"{_fmt(None if lat is None else 1000 * lat, digits=1)} |"
        )
    lines += ["", "SPL_i = S_i * p_i / max(p_i, l_i) (Anderson et al. 2018); p_i: fast-marching geodesic on the",
              "footprint-inflated free space; path ratio: driven / shortest over successful episodes.", ""]
    return "\n".join(lines)


REASON_COLORS = {"success": "tab:green", "collision": "tab:red", "fear_stop": "tab:orange",
                 "invalid_plan": "tab:purple", "planner_error": "tab:purple", "timeout": "tab:brown"}


def plot_bev(prepared, records: list[dict], path: str | Path, title: str = "") -> Path:
    """Bird's-eye PNG: occupancy, starts (circles), goals (stars), driven paths coloured by outcome,
    planned trajectories (thin grey)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = prepared.env
    occ = env.grid.occupied
    x0, y0 = env.origin
    res = env.resolution
    extent = (x0, x0 + occ.shape[0] * res, y0, y0 + occ.shape[1] * res)
    aspect = (extent[3] - extent[2]) / max(extent[1] - extent[0], 1e-6)
    fig, ax = plt.subplots(figsize=(9, max(3.0, 9 * aspect)))
    ax.imshow(occ.T, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.6, interpolation="nearest")
    from matplotlib.collections import LineCollection

    segments = [np.asarray(plan)[:, :2] for rec in records for plan in rec.get("plans", []) if len(plan) > 1]
    if segments:
        ax.add_collection(LineCollection(segments, colors="0.55", linewidths=0.4, alpha=0.5))
    for rec in records:
        d = np.asarray(rec.get("driven_path", []))
        c = REASON_COLORS.get(rec["reason"], "k")
        if d.ndim == 2 and len(d) > 1:
            ax.plot(d[:, 0], d[:, 1], color=c, lw=1.2)
        ax.plot(*rec["start"][:2], "o", color=c, ms=4)
        ax.plot(*rec["goal"][:2], "*", color="tab:blue", ms=7)
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=c, label=r) for r, c in REASON_COLORS.items() if r != "planner_error"]
    handles += [Line2D([], [], color="0.55", lw=0.6, label="planned"),
                Line2D([], [], color="tab:blue", marker="*", ls="", label="goal")]
    ax.legend(handles=handles, loc="upper right", fontsize=7, framealpha=0.8)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    ax.set_title(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(run) -> dict:
    """Write ``results.json``, ``results.md`` and ``bev_<scenario>.png`` into ``run.out_dir``."""
    results = results_dict(run)
    out = Path(run.out_dir)
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    (out / "results.md").write_text(results_markdown(results), encoding="utf-8")
    for p in run.prepared:
        name = p.scenario.name
        s = results["scenarios"][name]["summary"]
        title = f"{name} ({p.scenario.world}) - {run.planner}: SPL {_fmt(s['spl'])}, success {_fmt(s['success_rate'], True)}"
        safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)
        plot_bev(p, run.records[name], out / f"bev_{safe}.png", title)
    return results


def write_episode_gif(env, result, path: str | Path, fps: int = 6) -> Path:
    """GIF of one episode recorded with ``record_frames=True``: camera RGB, depth and a top view."""
    import imageio.v2 as imageio
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    occ = env.grid.occupied
    x0, y0 = env.origin
    res = env.resolution
    extent = (x0, x0 + occ.shape[0] * res, y0, y0 + occ.shape[1] * res)
    driven = np.asarray(result.driven_path)
    images = []
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for frame, pose, idx in result.frames:
        for a in axes:
            a.clear()
            a.set_xticks([])
            a.set_yticks([])
        axes[0].imshow(frame.rgb)
        axes[0].set_title("camera RGB")
        axes[1].imshow(frame.depth, cmap="viridis", vmin=0, vmax=10)
        axes[1].set_title("depth (0-10 m)")
        axes[2].imshow(occ.T, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.6)
        axes[2].plot(driven[: idx + 1, 0], driven[: idx + 1, 1], color="tab:green", lw=1.2)
        axes[2].plot(pose.x, pose.y, "o", color="tab:green", ms=4)
        axes[2].arrow(pose.x, pose.y, 0.6 * math.cos(pose.yaw), 0.6 * math.sin(pose.yaw), width=0.05, color="tab:green")
        axes[2].set_title(f"top view ({result.reason})")
        fig.tight_layout()
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    path = Path(path)
    imageio.mimsave(path, images, duration=1.0 / fps, loop=0)
    return path

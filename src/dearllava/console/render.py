"""Drawing and text for the console page: pure functions on arrays and runtime records (no viser).

Images are ``uint8 [H, W, 3]``; depth is metres (0 = no return); boxes are normalised
``[x1, y1, x2, y2]``; the map image has its first row at the world's largest y and its first column at
the smallest x (so it reads as a map seen from above, x to the right, y up).
"""

from __future__ import annotations

import math

import numpy as np

from dearllava.robot.ros_messages import draw_box

_TURBO: np.ndarray | None = None


def _turbo_lut() -> np.ndarray:
    global _TURBO
    if _TURBO is None:
        from matplotlib import colormaps

        _TURBO = (colormaps["turbo"](np.linspace(0.0, 1.0, 256))[:, :3] * 255).astype(np.uint8)
    return _TURBO


def depth_rgb(depth: np.ndarray, max_depth: float = 10.0) -> np.ndarray:
    """Depth (m) as a colour image: near = blue, far = red (turbo), no return (0, NaN, inf, > max) black."""
    d = np.asarray(depth, dtype=np.float32)
    valid = np.isfinite(d) & (d > 0) & (d <= max_depth)
    idx = np.zeros(d.shape, dtype=np.uint8)
    idx[valid] = np.clip(d[valid] * (255.0 / max_depth), 0, 255).astype(np.uint8)
    out = _turbo_lut()[idx]
    out[~valid] = 0
    return out


def rgb_with_box(rgb: np.ndarray, box, found: bool = True) -> np.ndarray:
    """A copy of the RGB image with the grounded box (yellow; red when the answer was not a find)."""
    return draw_box(rgb, box, (255, 215, 0) if found else (230, 40, 40), width=max(2, round(rgb.shape[1] / 160)))


def occupancy_rgb(occupied: np.ndarray) -> np.ndarray:
    """``occupied [nx, ny]`` (x index first) -> a map image (obstacles dark, free space light)."""
    occ = np.asarray(occupied, dtype=bool).T[::-1]  # rows: y from max to min; columns: x
    img = np.full(occ.shape + (3,), 236, dtype=np.uint8)
    img[occ] = (70, 74, 82)
    return img


def _fmt(v, unit: str = "", digits: int = 2) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}f}{unit}"


PHASE_WORDS = {
    "idle": "idle: type a target and press Start",
    "grounding": "grounding the target",
    "driving": "driving",
    "holding": "holding (zero command)",
    "stopped": "stopped",
    "shutdown": "shut down",
}


def status_markdown(status, grounding=None) -> str:
    """The status block: phase, reason and message, query, mu, distances, plans and the command."""
    if status is None:
        return "**Phase:** waiting for the control loop"
    phase = status.phase
    head = f"**Phase:** `{phase}`" + (f" ({status.reason})" if status.reason else "")
    lines = [head, "", status.message or PHASE_WORDS.get(phase, ""), ""]
    cmd = status.command or {}
    steer = cmd.get("steer")
    rows = [
        ("query", status.query or "-"),
        ("μ (collision probability)", _fmt(status.mu)),
        ("distance to goal", _fmt(status.distance_to_goal_m, " m")),
        ("driven", _fmt(status.driven_m, " m")),
        ("plans", str(status.plans)),
        ("command", f"v {_fmt(cmd.get('v'), ' m/s')}, ω {_fmt(cmd.get('yaw_rate'), ' rad/s')}"
                    + (f", steer {_fmt(steer, ' rad')}" if steer is not None else "")),
    ]
    if status.goal_odom is not None:
        g = status.goal_odom
        rows.insert(2, ("goal (odom)", f"({g[0]:.2f}, {g[1]:.2f}) m"))
    lines += ["| | |", "|---|---|"] + [f"| {k} | {v} |" for k, v in rows]
    return "\n".join(lines)


def answer_markdown(grounding) -> str:
    """The raw grounding answer, its status and latency."""
    if grounding is None:
        return "**Answer:** - (no grounding yet)"
    raw = (grounding.raw or "").replace("|", "/").replace("`", "'")
    if len(raw) > 120:
        raw = raw[:117] + "..."
    text = f"**Answer:** `{raw}` → {grounding.status} ({grounding.latency_s * 1000:.0f} ms)"
    if grounding.message and grounding.status != "found":
        text += f"  \n{grounding.message}"
    return text


#: Latency rows, in this order (others follow, sorted); values are seconds.
LATENCY_ORDER = ("ground", "plan", "tick", "sanitise", "decode_rgb", "decode_depth", "decode_odometry",
                 "encode_cmd_vel", "encode_path")


def latency_markdown(latencies_s: dict | None, extra: dict | None = None) -> str:
    """Per-stage latencies (ms) of the runtime (and the transport), then the console's own (``extra``)."""
    lat = dict(latencies_s or {})
    keys = [k for k in LATENCY_ORDER if k in lat] + sorted(k for k in lat if k not in LATENCY_ORDER)
    rows = [f"| {k} | {lat[k] * 1000:.1f} |" for k in keys if lat[k] is not None]
    rows += [f"| {k} | {v * 1000:.1f} |" for k, v in (extra or {}).items() if v is not None]
    if not rows:
        return "**Latencies:** none yet"
    return "\n".join(["| stage | ms |", "|---|---:|"] + rows)

"""Trace of one agent run: camera frames with the box, a top view with goal and paths, indicators JSON.

Files written into ``out_dir``::

    grounding_<k>.png   the RGB view of each grounding with the predicted box (yellow) and, when
                        known, the true box of every entity the query describes (green)
    frame_<k>.png       RGB views recorded during the planning phase (``record_frames``)
    topview.png         occupancy, start, driven path, planned paths, goal (star), true targets (crosses)
    trace.json          AgentResult.to_dict() plus the indicators
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def _draw_box(img, box, color, width: int = 2):
    from PIL import ImageDraw

    d = ImageDraw.Draw(img)
    W, H = img.size
    d.rectangle([box[0] * W, box[1] * H, box[2] * W - 1, box[3] * H - 1], outline=color, width=width)


def write_trace(result, env, out_dir, indicators: dict | None = None, target=None, start=None) -> Path:
    """Write the files listed in the module doc; returns ``out_dir``.

    ``target``: the true target entity, or a list of every entity the query describes (all drawn).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    from dearllava.agent.indicators import true_box

    targets = [] if target is None else (list(target) if isinstance(target, (list, tuple)) else [target])
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for k, g in enumerate(result.groundings):
        if g.rgb is None:
            continue
        img = Image.fromarray(np.asarray(g.rgb, dtype=np.uint8))
        for t in targets if g.instance is not None else []:
            tb = true_box(g.instance, t.id)
            if tb is not None:
                _draw_box(img, tb.as_list(), (40, 200, 60))
        if g.answer.box is not None:
            _draw_box(img, g.answer.box.as_list(), (255, 220, 0), 3)
        img.save(out / f"grounding_{k}.png")
    ep = result.episode
    if ep is not None:
        for k, (frame, _pose, _idx) in enumerate(ep.frames[:: max(1, len(ep.frames) // 8)] if ep.frames else []):
            if frame.rgb is not None:
                Image.fromarray(frame.rgb).save(out / f"frame_{k}.png")

    occ = env.grid.occupied
    x0, y0 = env.origin
    res = env.resolution
    extent = (x0, x0 + occ.shape[0] * res, y0, y0 + occ.shape[1] * res)
    fig, ax = plt.subplots(figsize=(7, 7 * (extent[3] - extent[2]) / max(extent[1] - extent[0], 1e-6) + 0.5))
    ax.imshow(occ.T, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.6, interpolation="nearest")
    if ep is not None:
        for p in ep.plans:
            p = np.asarray(p)
            if p.ndim == 2 and len(p) > 1:
                ax.plot(p[:, 0], p[:, 1], color="0.55", lw=0.5)
        d = np.asarray(ep.driven_path)
        ax.plot(d[:, 0], d[:, 1], color="tab:green", lw=1.5, label=f"driven ({ep.reason})")
    if start is not None:
        ax.plot(start[0], start[1], "o", color="tab:green", ms=6, label="start")
    if result.goal_world is not None:
        ax.plot(result.goal_world[0], result.goal_world[1], "*", color="tab:blue", ms=12, label="grounded goal")
    for i, t in enumerate(targets):
        p = t.position_at(0.0)
        ax.plot(p[0], p[1], "x", color="tab:red", ms=9, mew=2, label="true target" if i == 0 else None)
    for e in env.world.dynamic_entities:
        x, y, _ = e.motion.pose_at(ep.time_s if ep is not None else 0.0)
        ax.plot(x, y, ".", color="tab:purple", ms=6)
    ax.set_title(f'"{result.query}": {result.status}')
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "topview.png", dpi=110)
    plt.close(fig)
    data = result.to_dict()
    data["indicators"] = indicators
    (out / "trace.json").write_text(json.dumps(data, indent=1, default=float) + "\n")
    return out

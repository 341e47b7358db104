"""Top-view PNG of a world (matplotlib): obstacles as filled xy hulls coloured by class, people marked
and labelled, walking people's loops drawn. World frame, metres."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from dearllava.sim.world import World


def _hull(points: np.ndarray) -> np.ndarray | None:
    try:
        h = ConvexHull(points)
    except (QhullError, ValueError):
        return None
    return points[h.vertices]


def plot_world(world: World, ax, time_s: float = 0.0, label_people: bool = True) -> None:
    """Draw ``world`` into the matplotlib axes ``ax`` (x right, y up, metres)."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    cmap = plt.get_cmap("tab20")
    classes = sorted({e.cls for e in world.entities if e.cls not in ("floor", "person")})
    col = {c: cmap(k % 20) for k, c in enumerate(classes)}
    seen = set()
    for e in world.static_entities:
        if e.cls in ("floor", "ceiling", "person"):
            continue
        v = np.asarray(e.mesh.vertices)
        v = v[v[:, 2] > 0.02]
        if len(v) < 3:
            continue
        poly = _hull(v[:, :2])
        if poly is None:
            continue
        ax.add_patch(Polygon(poly, closed=True, facecolor=col[e.cls], edgecolor="k", linewidth=0.3,
                             label=None if e.cls in seen else e.cls))
        seen.add(e.cls)
    for e in world.of_class("person"):
        p = e.position_at(time_s)
        pose = e.attributes.get("pose", "standing")
        marker = {"standing": "o", "sitting": "s", "lying": "X"}.get(pose, "o")
        ax.plot(p[0], p[1], marker, color=np.asarray(e.color) / 255.0, markeredgecolor="k", markersize=8)
        if e.dynamic:
            loop = np.vstack([e.motion.points, e.motion.points[:1]])
            ax.plot(loop[:, 0], loop[:, 1], "--", color="k", linewidth=0.6)
        if label_people:
            ax.annotate(e.description or pose, (p[0], p[1]), textcoords="offset points", xytext=(4, 4),
                        fontsize=6)
    (x0, y0), (x1, y1) = world.bounds
    ax.set_xlim(x0 - 0.5, x1 + 0.5)
    ax.set_ylim(y0 - 0.5, y1 + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(world.name)
    ax.legend(loc="upper right", fontsize=6, framealpha=0.8)


def save_top_view(world: World, path, time_s: float = 0.0, dpi: int = 150) -> Path:
    """Write a top-view PNG of ``world`` to ``path``; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (x0, y0), (x1, y1) = world.bounds
    aspect = (y1 - y0) / max(x1 - x0, 1e-6)
    fig, ax = plt.subplots(figsize=(8, max(3.0, 8 * aspect)))
    plot_world(world, ax, time_s)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path

"""Outdoor families: ``forest`` (a central building among trees) and ``campus`` (facades, round towers)."""

from __future__ import annotations

import numpy as np

from dearllava.sim import primitives as prim
from dearllava.sim.generators.common import CLOTHES, OBJECT_COLORS, Placer, pick
from dearllava.sim.generators.registry import register
from dearllava.sim.world import WaypointLoop, World, WorldBuilder


def _scatter_trees(b: WorldBuilder, placer: Placer, rng, density: float, spacing: float, margin: float,
                   bounds) -> int:
    """Poisson-like tree scatter: ``density`` trees per m^2, trunk centres >= ``spacing`` apart."""
    (x0, y0), (x1, y1) = bounds
    n_try = int(density * (x1 - x0) * (y1 - y0) * 1.6)
    n = 0
    target = int(density * (x1 - x0) * (y1 - y0))
    for _ in range(n_try):
        if n >= target:
            break
        x, y = rng.uniform(x0 + margin, x1 - margin), rng.uniform(y0 + margin, y1 - margin)
        r = float(rng.uniform(0.12, 0.3))
        if not placer.try_place((x, y), (spacing, spacing)):
            continue
        conifer = bool(rng.random() < 0.5)
        h = float(rng.uniform(4.0, 9.0))
        b.add_mesh("tree", prim.tree((x, y), h, r, float(rng.uniform(1.0, 2.2)), conifer),
                   color="dark green" if conifer else "green",
                   description=f"a {'conifer' if conifer else 'leafy'} tree",
                   attributes={"kind": "conifer" if conifer else "deciduous"})
        n += 1
    return n


@register("forest")
def forest(seed: int) -> World:
    rng = np.random.default_rng(seed)
    S = float(rng.uniform(34.0, 40.0))
    bounds = ((0.0, 0.0), (S, S))
    b = WorldBuilder("forest", bounds, floor_color="brown")
    placer = Placer(bounds)
    c = S / 2
    bw, bd = rng.uniform(6, 9), rng.uniform(5, 7)
    col = pick(rng, ("white", "beige", "grey"))
    b.add_box("building", (c, c), (bw, bd, rng.uniform(3.5, 6.0)), color=col,
              description=f"the {col} building in the middle of the forest")
    placer.mark((c, c), (bw + 4.0, bd + 4.0))  # a clear ring around the building
    # a low fence segment and rocks
    density = float(rng.uniform(0.04, 0.12))
    # people first (so trees avoid them): injured person next to the building, a hiker standing
    side = pick(rng, (-1, 1))
    b.add_person((c + side * (bw / 2 + 1.2), c), yaw=np.pi / 2, pose="lying", color="red",
                 description="the injured person lying next to the building",
                 attributes={"relation": "next to the building", "injured": True, "clothes": "red"})
    hx, hy = rng.uniform(4, S - 4), pick(rng, (rng.uniform(3, c - bd / 2 - 3), rng.uniform(c + bd / 2 + 3, S - 3)))
    placer.mark((hx, hy), (1.5, 1.5))
    cl = pick(rng, CLOTHES)
    b.add_person((hx, hy), yaw=rng.uniform(0, 6.28), color=cl, description=f"the hiker in {cl} standing among the trees",
                 attributes={"relation": "among the trees", "clothes": cl})
    # a walker circling the building on the clear ring
    ring = [(c - bw / 2 - 1.0, c - bd / 2 - 1.0), (c + bw / 2 + 1.0, c - bd / 2 - 1.0),
            (c + bw / 2 + 1.0, c + bd / 2 + 1.0), (c - bw / 2 - 1.0, c + bd / 2 + 1.0)]
    b.add_person((0, 0), color="yellow", motion=WaypointLoop(ring, speed=float(rng.uniform(0.5, 1.0))),
                 description="the person walking around the building",
                 attributes={"relation": "walking around the building", "clothes": "yellow"})
    for _ in range(int(rng.integers(3, 8))):
        x, y, r = rng.uniform(2, S - 2), rng.uniform(2, S - 2), rng.uniform(0.3, 0.8)
        if placer.try_place((x, y), (2 * r + 1.5, 2 * r + 1.5)):
            b.add_mesh("rock", prim.sphere((x, y, r * 0.3), r), color="grey", description="a rock")
    n = _scatter_trees(b, placer, rng, density, spacing=2.2, margin=0.5, bounds=bounds)
    world = b.build()
    world.meta["tree_density_per_m2"] = n / (S * S)
    return world


@register("campus")
def campus(seed: int) -> World:
    rng = np.random.default_rng(seed)
    S = float(rng.uniform(34.0, 40.0))
    bounds = ((0.0, 0.0), (S, S))
    b = WorldBuilder("campus", bounds, floor_color="grey")
    placer = Placer(bounds)
    # building facades along two or three sides (with window stripes as separate entities)
    facades = [("north", (S / 2, S - 2.5), (S * 0.8, 5.0)), ("west", (2.5, S / 2), (5.0, S * 0.6))]
    if rng.random() < 0.6:
        facades.append(("east", (S - 2.5, S * 0.35), (5.0, S * 0.45)))
    for side, (x, y), (sx, sy) in facades:
        col = pick(rng, ("beige", "white", "brown", "grey"))
        h = float(rng.uniform(6, 12))
        b.add_box("building", (x, y), (sx, sy, h), color=col, description=f"the {col} building on the {side} side")
        placer.mark((x, y), (sx + 1.0, sy + 1.0))
        along_x = sx > sy
        n_win = int((sx if along_x else sy) // 3)
        for k in range(n_win):
            t = (k + 0.5) / n_win - 0.5
            wx = x + t * sx if along_x else x + (sx / 2 + 0.01) * (1 if side == "west" else -1)
            wy = y + (-(sy / 2 + 0.01) if side == "north" else 0) if along_x else y + t * sy
            b.add_box("window", (wx, wy), (1.2, 0.04, 1.4) if along_x else (0.04, 1.2, 1.4), z0=1.2,
                      color="cyan", description=f"a window of the {side} building")
    ly = S * 0.2  # the walker's loop (added last) stays clear of furniture
    placer.mark(((7.0 + S - 7.0) / 2, ly + 0.5), (S - 12.0, 3.0), reserve=True)
    # round towers (curved geometry)
    for k in range(int(rng.integers(1, 3))):
        for _ in range(30):
            r = float(rng.uniform(1.5, 3.0))
            x, y = rng.uniform(8, S - 8), rng.uniform(6, S - 10)
            if placer.try_place((x, y), (2 * r + 3, 2 * r + 3)):
                col = pick(rng, ("white", "brown", "beige"))
                b.add_cylinder("tower", (x, y), r, float(rng.uniform(6, 14)), color=col,
                               description=f"the round {col} tower")
                break
    # benches, lamps, trees; people around a bench
    benches = []
    for _ in range(int(rng.integers(3, 6))):
        for _ in range(30):
            x, y, yaw = rng.uniform(6, S - 6), rng.uniform(4, S - 8), float(pick(rng, (0.0, np.pi / 2, np.pi)))
            if placer.try_place((x, y), (3.6, 3.6)):
                col = pick(rng, ("brown", "green", "black"))
                benches.append((b.add_mesh("bench", prim.bench((x, y), yaw), color=col,
                                           description=f"the {col} bench"), (x, y), yaw))
                break
    if benches:
        e, (x, y), yaw = benches[0]
        fwd = np.array([-np.sin(yaw), np.cos(yaw)])  # bench front (+y of its own frame) ... seat faces +y
        b.add_person((x + 1.3 * fwd[0], y + 1.3 * fwd[1]), yaw=yaw, pose="lying", color="red",
                     description="the injured person lying next to the bench",
                     attributes={"relation": "next to the bench", "injured": True, "clothes": "red",
                                 "near": e.id})
    if len(benches) > 1:
        e, (x, y), yaw = benches[1]
        cl = pick(rng, CLOTHES)
        b.add_person((x, y), yaw=yaw + np.pi / 2, pose="sitting", color=cl,
                     description=f"the person in {cl} sitting on the bench",
                     attributes={"relation": "on the bench", "clothes": cl, "near": e.id})
    for _ in range(2):
        for _ in range(30):
            x, y = rng.uniform(6, S - 6), rng.uniform(4, S - 8)
            if placer.try_place((x, y), (1.5, 1.5)):
                cl = pick(rng, CLOTHES)
                b.add_person((x, y), yaw=rng.uniform(0, 6.28), color=cl,
                             description=f"the person in {cl} standing on the square",
                             attributes={"relation": "on the square", "clothes": cl})
                break
    for _ in range(int(rng.integers(4, 9))):
        x, y = rng.uniform(6, S - 2), rng.uniform(2, S - 7)
        if placer.try_place((x, y), (1.5, 1.5)):
            b.add_cylinder("lamp", (x, y), 0.08, 3.5, color="black", description="a lamp post")
    for _ in range(int(rng.integers(3, 6))):
        x, y = rng.uniform(6, S - 6), rng.uniform(2, S - 8)
        col = pick(rng, OBJECT_COLORS)
        if placer.try_place((x, y), (2.0, 2.0)):
            b.add_box("box", (x, y), (0.6, 0.6, 0.6), color=col, description=f"the {col} box")
    _scatter_trees(b, placer, rng, 0.01, spacing=3.0, margin=2.0, bounds=bounds)
    b.add_person((0, 0), color="purple", description="the person walking across the square",
                 motion=WaypointLoop([(7.0, ly), (S - 7.0, ly), (S - 7.0, ly + 1.0), (7.0, ly + 1.0)],
                                     speed=float(rng.uniform(0.8, 1.3))),
                 attributes={"relation": "walking across the square", "clothes": "purple"})
    return b.build()

"""``office``: a cluttered lab, obstacles on ~45% of the floor, narrow aisles, overhanging desk tops.

Layout: long rows of back-to-back furniture (``BLOCK_DEPTH`` m deep) separated by narrow aisles
(1.2-1.4 m), with cross aisles every 6-7 m. Each half of a row is cut into slots holding a desk (top
slab on inset legs, so the top overhangs; chair tucked under or a person sitting at it), a shelf, a
cabinet or a stack of boxes. The obstacle share of the floor is ~``TARGET_DENSITY``, measured on the
real occupancy grid in the tests.
"""

from __future__ import annotations

import numpy as np

from dearllava.sim import primitives as prim
from dearllava.sim.generators.common import CLOTHES, OBJECT_COLORS, pick
from dearllava.sim.generators.registry import register
from dearllava.sim.world import WaypointLoop, World, WorldBuilder

TARGET_DENSITY = 0.45
BLOCK_DEPTH = 2.0


@register("office")
def office(seed: int) -> World:
    rng = np.random.default_rng(seed)
    aisle = float(rng.uniform(1.2, 1.4))
    period_y = aisle + BLOCK_DEPTH
    period_x = float(rng.uniform(7.0, 8.0))
    nx, ny = int(rng.integers(3, 5)), int(rng.integers(5, 7))
    W, H = nx * period_x + aisle, ny * period_y + aisle
    b = WorldBuilder("office", ((0.0, 0.0), (W, H)), floor_color="grey")
    for p0, p1 in (((0, 0), (W, 0)), ((W, 0), (W, H)), ((W, H), (0, H)), ((0, H), (0, 0))):
        b.add_wall(p0, p1, thickness=0.2, height=2.8, color="white", description="a wall of the lab")
    half = BLOCK_DEPTH / 2
    people = {"sitting": 0}
    for i in range(nx):
        bx0, bx1 = aisle + i * period_x, (i + 1) * period_x
        n_slots = max(int((bx1 - bx0) // 1.6), 1)
        sl = (bx1 - bx0) / n_slots
        for j in range(ny):
            by0 = aisle + j * period_y
            for side, yc, face in ((0, by0 + half / 2, -1.0), (1, by0 + 1.5 * half, 1.0)):
                for k in range(n_slots):
                    x = bx0 + (k + 0.5) * sl
                    _fill_slot(b, rng, x, yc, sl - 0.08, half - 0.04, face, people)
    return _office_people(b, rng, W, H, aisle, period_x, period_y, nx, ny)


def _fill_slot(b, rng, x, y, L, D, face, people) -> None:
    """One slot (L along x, D deep) of a row half whose open side faces the aisle at ``face`` (+/-1 y)."""
    kind = pick(rng, ("desk", "desk", "desk", "shelf", "cabinet", "boxes"))
    col = pick(rng, OBJECT_COLORS)
    if kind == "desk":
        desk_col = pick(rng, ("white", "grey", "brown"))
        desk = b.add_mesh("desk", prim.table((x, y), (L, D, 0.75)), color=desk_col,
                          description=f"the {desk_col} lab desk")
        seat = (x + rng.uniform(-0.2, 0.2), y + face * (D / 2 - 0.25))
        yaw = -face * np.pi / 2  # facing into the desk
        if people["sitting"] < 2 and rng.random() < 0.25:
            people["sitting"] += 1
            c = pick(rng, CLOTHES)
            b.add_person((seat[0], y + face * (D / 2 - 0.05)), yaw=yaw, pose="sitting", color=c,
                         description=f"the person in {c} sitting at the lab desk",
                         attributes={"relation": "at the lab desk", "clothes": c, "near": desk.id})
        else:
            b.add_mesh("chair", prim.chair(seat, yaw), color=col, description=f"the {col} chair at a desk")
    elif kind == "shelf":
        b.add_mesh("shelf", prim.shelf((x, y), (L, D, float(rng.uniform(1.5, 2.2))), 0.0 if face > 0 else np.pi),
                   color=col, description=f"the {col} shelf")
    elif kind == "cabinet":
        b.add_box("cabinet", (x, y), (L, D, float(rng.uniform(0.8, 1.9))), color=col,
                  description=f"the {col} cabinet")
    else:
        for bi in range(2):
            for bj in range(2):
                c2 = pick(rng, OBJECT_COLORS)
                b.add_box("box", (x + (bi - 0.5) * L / 2, y + (bj - 0.5) * D / 2), (L / 2 - 0.04, D / 2 - 0.04,
                          float(rng.uniform(0.4, 1.2))), color=c2, description=f"the {c2} box")


def _office_people(b, rng, W, H, aisle, period_x, period_y, nx, ny) -> World:
    # people in the aisles (at crossings, which are wider) and a walker along one aisle
    ix, iy = int(rng.integers(1, nx)), int(rng.integers(1, ny))
    c = pick(rng, CLOTHES)
    b.add_person((ix * period_x + aisle / 2, iy * period_y + aisle / 2), yaw=rng.uniform(0, 6.28), color=c,
                 description=f"the person in {c} standing at the aisle crossing",
                 attributes={"relation": "at the aisle crossing", "clothes": c})
    jx = int(rng.integers(0, nx))
    b.add_person((jx * period_x + aisle + 2.0, aisle / 2), yaw=0.0, pose="lying", color="red",
                 description="the injured person lying in the aisle",
                 attributes={"relation": "lying in the aisle", "injured": True, "clothes": "red"})
    ay = int(rng.integers(0, ny + 1)) * period_y + aisle / 2
    b.add_person((0, 0), color="orange", description="the person walking along the aisle",
                 motion=WaypointLoop([(aisle / 2, ay), (W - aisle / 2, ay)], speed=float(rng.uniform(0.5, 1.0)),
                                     phase_m=float(rng.uniform(0, W))),
                 attributes={"relation": "walking along the aisle", "clothes": "orange"})
    return b.build()

"""``warehouse``: rows of tall racks with goods, pallets, pillars, wide aisles and workers."""

from __future__ import annotations

import numpy as np

from dearllava.sim import primitives as prim
from dearllava.sim.generators.common import CLOTHES, OBJECT_COLORS, Placer, pick
from dearllava.sim.generators.registry import register
from dearllava.sim.world import WaypointLoop, World, WorldBuilder


@register("warehouse")
def warehouse(seed: int) -> World:
    rng = np.random.default_rng(seed)
    n_rows = int(rng.integers(4, 7))
    aisle = float(rng.uniform(2.2, 3.0))
    rack_d = 1.0
    L = float(rng.uniform(22.0, 30.0))
    W = L + 2 * 3.0
    H = n_rows * (rack_d + aisle) + aisle
    bounds = ((0.0, 0.0), (W, H))
    b = WorldBuilder("warehouse", bounds, floor_color="grey")
    placer = Placer(bounds)
    for p0, p1 in (((0, 0), (W, 0)), ((W, 0), (W, H)), ((W, H), (0, H)), ((0, H), (0, 0))):
        b.add_wall(p0, p1, thickness=0.25, height=6.0, color="light grey", description="a warehouse wall")
    placer.mark((W / 2, H / 2), (W, H), reserve=False)
    placer.used[:] = False
    for k in range(n_rows):
        y = aisle + k * (rack_d + aisle) + rack_d / 2
        x = 3.0
        while x < 3.0 + L - 2.0:
            seg = float(min(rng.uniform(3.0, 6.0), 3.0 + L - x))
            col = pick(rng, ("orange", "blue", "yellow"))
            b.add_mesh("rack", prim.shelf((x + seg / 2, y), (seg, rack_d, 3.0), 0.0, levels=4), color=col,
                       description=f"the {col} rack in row {k + 1}", attributes={"row": k + 1})
            placer.mark((x + seg / 2, y), (seg, rack_d + 0.2))
            for _ in range(int(rng.integers(1, 4))):  # goods on the bottom level
                gx = x + rng.uniform(0.5, seg - 0.5)
                gc = pick(rng, OBJECT_COLORS)
                b.add_box("box", (gx, y), (0.6, 0.6, 0.5), z0=0.03, color=gc,
                          description=f"the {gc} box on rack row {k + 1}")
            x += seg + float(rng.uniform(1.6, 2.5))  # cross passage
    for _ in range(int(rng.integers(3, 7))):  # pallets with boxes in the aisles' ends
        for _ in range(30):
            x, y = pick(rng, (rng.uniform(0.8, 2.2), rng.uniform(W - 2.2, W - 0.8))), rng.uniform(1.0, H - 1.0)
            if placer.try_place((x, y), (1.2, 1.0), margin=0.3):
                col = pick(rng, OBJECT_COLORS)
                b.add_box("pallet", (x, y), (1.2, 1.0, 0.15), color="brown", description="a pallet")
                b.add_box("box", (x, y), (1.0, 0.8, float(rng.uniform(0.4, 1.2))), z0=0.15, color=col,
                          description=f"the {col} box on a pallet")
                break
    cl = pick(rng, CLOTHES)
    ay = aisle / 2 + int(rng.integers(0, n_rows + 1)) * (rack_d + aisle)
    b.add_person((rng.uniform(4, W - 4), ay + 0.5), yaw=0.0, color=cl,
                 description=f"the worker in {cl} standing in the aisle",
                 attributes={"relation": "in the aisle", "clothes": cl})
    ay2 = aisle / 2 + int(rng.integers(0, n_rows + 1)) * (rack_d + aisle)
    b.add_person((rng.uniform(4, W - 4), ay2 - 0.3), yaw=0.0, pose="lying", color="red",
                 description="the injured worker lying in the aisle",
                 attributes={"relation": "in the aisle", "injured": True, "clothes": "red"})
    b.add_person((0, 0), color="yellow", description="the worker walking along the aisle",
                 motion=WaypointLoop([(1.5, ay), (W - 1.5, ay)], speed=float(rng.uniform(0.7, 1.2))),
                 attributes={"relation": "walking along the aisle", "clothes": "yellow"})
    return b.build()

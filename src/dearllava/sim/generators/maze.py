"""``maze``: a perfect maze (randomised depth-first search) of 3 m cells with a few extra openings."""

from __future__ import annotations

import numpy as np

from dearllava.sim.generators.common import CLOTHES, OBJECT_COLORS, pick
from dearllava.sim.generators.registry import register
from dearllava.sim.world import World, WorldBuilder


@register("maze")
def maze(seed: int) -> World:
    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(6, 9)), int(rng.integers(6, 9))
    cell = float(rng.uniform(2.6, 3.2))
    W, H = n * cell, m * cell
    b = WorldBuilder("maze", ((0.0, 0.0), (W, H)), floor_color="beige")
    # walls between cells: east[i, j] between (i, j) and (i+1, j); north[i, j] between (i, j) and (i, j+1)
    east = np.ones((n, m), bool)
    north = np.ones((n, m), bool)
    seen = np.zeros((n, m), bool)
    stack = [(0, 0)]
    seen[0, 0] = True
    while stack:
        i, j = stack[-1]
        nbrs = [(i + di, j + dj) for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
                if 0 <= i + di < n and 0 <= j + dj < m and not seen[i + di, j + dj]]
        if not nbrs:
            stack.pop()
            continue
        a, c = nbrs[int(rng.integers(0, len(nbrs)))]
        if a != i:
            east[min(a, i), j] = False
        else:
            north[i, min(c, j)] = False
        seen[a, c] = True
        stack.append((a, c))
    # loops: open ~10% of the remaining inner walls
    east[rng.random((n, m)) < 0.1] = False
    north[rng.random((n, m)) < 0.1] = False
    colors = ("beige", "white", "light grey")
    wall = {"thickness": 0.2, "height": 2.2}
    for p0, p1 in (((0, 0), (W, 0)), ((W, 0), (W, H)), ((W, H), (0, H)), ((0, H), (0, 0))):
        b.add_wall(p0, p1, color="grey", description="an outer wall of the maze", **wall)
    for i in range(n):
        for j in range(m):
            if i < n - 1 and east[i, j]:
                x = (i + 1) * cell
                b.add_wall((x, j * cell), (x, (j + 1) * cell), color=pick(rng, colors),
                           description="a maze wall", **wall)
            if j < m - 1 and north[i, j]:
                y = (j + 1) * cell
                b.add_wall((i * cell, y), ((i + 1) * cell, y), color=pick(rng, colors),
                           description="a maze wall", **wall)
    # landmarks: coloured boxes in dead-end corners and two people
    cells = [(i, j) for i in range(n) for j in range(m)]
    picks = rng.permutation(len(cells))
    for k in picks[:4]:
        i, j = cells[k]
        col = pick(rng, OBJECT_COLORS)
        b.add_box("box", ((i + 0.25) * cell, (j + 0.25) * cell), (0.5, 0.5, 0.6), color=col,
                  description=f"the {col} box in a corner of the maze")
    i, j = cells[picks[4]]
    cl = pick(rng, CLOTHES)
    b.add_person(((i + 0.5) * cell, (j + 0.5) * cell), yaw=rng.uniform(0, 6.28), color=cl,
                 description=f"the person in {cl} standing in the maze",
                 attributes={"relation": "in the maze", "clothes": cl})
    i, j = cells[picks[5]]
    b.add_person(((i + 0.5) * cell, (j + 0.75) * cell), yaw=0.0, pose="lying", color="red",
                 description="the injured person lying in the maze",
                 attributes={"relation": "in the maze", "injured": True, "clothes": "red"})
    return b.build()

"""``indoor``: a hallway with rooms on both sides, doors, desks, chairs, shelves, boxes and people."""

from __future__ import annotations

import numpy as np

from dearllava.sim import primitives as prim
from dearllava.sim.generators.common import CLOTHES, OBJECT_COLORS, Placer, pick
from dearllava.sim.generators.registry import register
from dearllava.sim.world import WaypointLoop, World, WorldBuilder

WALL_T = 0.15
WALL_H = 2.6
DOOR_W = 1.6
HALL_W = 3.0


def furnish_room(b: WorldBuilder, placer: Placer, rng, x0, y0, x1, y1, door_xy, window_side, label,
                 people: list) -> None:
    """Desks with chairs, shelves against walls and boxes inside the room [x0, x1] x [y0, y1]."""
    placer.mark(door_xy, (DOOR_W + 0.6, 3.0), reserve=True)  # keep the door approach clear
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    placer.mark((cx, cy), (1.2, 1.2), reserve=True)           # and the room centre
    win_y = y1 if window_side == "north" else y0
    # desks (table slab on legs) with a chair; the first one by the window
    n_desks = int(rng.integers(1, 3))
    for k in range(n_desks):
        for _ in range(30):
            L, D = rng.uniform(1.2, 1.8), rng.uniform(0.6, 0.8)
            if k == 0:
                x = rng.uniform(x0 + L / 2 + 0.3, x1 - L / 2 - 0.3)
                y = win_y - np.sign(win_y - cy) * (D / 2 + 0.25)
            else:
                x, y = rng.uniform(x0 + 1, x1 - 1), rng.uniform(y0 + 1, y1 - 1)
            chair_dir = -np.sign(win_y - cy) if k == 0 else pick(rng, (-1.0, 1.0))
            foot = (L, D + 1.0)
            fc = (x, y + chair_dir * 0.5)
            if placer.try_place(fc, foot, 0.0, margin=0.1):
                near_window = k == 0
                rel = "by the window" if near_window else f"in {label}"
                desk_color = pick(rng, ("brown", "white", "grey", "beige"))
                desk = b.add_mesh("desk", prim.table((x, y), (L, D, 0.75)), color=desk_color,
                                  description=f"the {desk_color} desk {rel}",
                                  attributes={"relation": rel, "room": label})
                chair_xy = (x, y + chair_dir * (D / 2 + 0.35))
                chair_yaw = np.pi / 2 if chair_dir < 0 else -np.pi / 2  # facing the desk
                occupied = len(people) < 2 and rng.random() < 0.7
                if occupied:
                    c = pick(rng, CLOTHES)
                    people.append(b.add_person(chair_xy, yaw=chair_yaw, pose="sitting", color=c,
                                               description=f"the person sitting at the desk {rel}",
                                               attributes={"relation": f"at the desk {rel}", "clothes": c,
                                                           "near": desk.id}))
                else:
                    cc = pick(rng, OBJECT_COLORS)
                    b.add_mesh("chair", prim.chair(chair_xy, chair_yaw), color=cc,
                               description=f"the {cc} chair at the desk {rel}", attributes={"near": desk.id})
                break
    # shelves along the side walls
    for _ in range(int(rng.integers(1, 3))):
        for _ in range(20):
            L, D, H = rng.uniform(0.8, 1.6), 0.4, rng.uniform(1.2, 2.0)
            side = pick(rng, ("west", "east"))
            x = x0 + D / 2 + 0.05 if side == "west" else x1 - D / 2 - 0.05
            y = rng.uniform(y0 + L / 2 + 0.2, y1 - L / 2 - 0.2)
            yaw = -np.pi / 2 if side == "west" else np.pi / 2
            if placer.try_place((x, y), (D, L), 0.0, margin=0.05):
                col = pick(rng, OBJECT_COLORS)
                b.add_mesh("shelf", prim.shelf((x, y), (L, D, H), yaw), color=col,
                           description=f"the {col} shelf in {label}", attributes={"room": label})
                break
    # boxes
    for _ in range(int(rng.integers(1, 4))):
        for _ in range(20):
            s = rng.uniform(0.3, 0.7)
            x, y = rng.uniform(x0 + 0.5, x1 - 0.5), rng.uniform(y0 + 0.5, y1 - 0.5)
            yaw = rng.uniform(0, np.pi)
            if placer.try_place((x, y), (s, s), yaw, margin=0.1):
                col = pick(rng, OBJECT_COLORS)
                b.add_box("box", (x, y), (s, s, rng.uniform(0.3, 0.8)), yaw=yaw, color=col,
                          description=f"the {col} box in {label}", attributes={"room": label})
                break


@register("indoor")
def indoor(seed: int) -> World:
    rng = np.random.default_rng(seed)
    n_rooms = int(rng.integers(4, 6))  # per side
    room_w = rng.uniform(5.0, 6.5, size=(2, n_rooms))
    room_d = rng.uniform(4.5, 6.0, size=2)
    W = float(max(room_w[0].sum(), room_w[1].sum()))
    H = float(room_d[0] + HALL_W + room_d[1])
    bounds = ((0.0, 0.0), (W, H))
    b = WorldBuilder("indoor", bounds, floor_color="light grey")
    placer = Placer(bounds)
    wall = {"thickness": WALL_T, "height": WALL_H, "color": "beige"}
    # outer walls
    for p0, p1 in (((0, 0), (W, 0)), ((W, 0), (W, H)), ((W, H), (0, H)), ((0, H), (0, 0))):
        b.add_wall(p0, p1, description="an outer wall", **wall)
    placer.mark((W / 2, 0), (W, 0.4))
    placer.mark((W / 2, H), (W, 0.4))
    placer.mark((0, H / 2), (0.4, H))
    placer.mark((W, H / 2), (0.4, H))
    hall_y0, hall_y1 = room_d[0], room_d[0] + HALL_W
    placer.mark((W / 2, (hall_y0 + hall_y1) / 2), (W, HALL_W - 0.2), reserve=True)
    people: list = []
    room_no = 0
    for side in (0, 1):
        ry0, ry1 = (0.0, hall_y0) if side == 0 else (hall_y1, H)
        wall_y = hall_y0 if side == 0 else hall_y1
        xs = np.concatenate([[0.0], np.cumsum(room_w[side])])
        xs[-1] = W
        for k in range(n_rooms):
            x0, x1 = xs[k], xs[k + 1]
            room_no += 1
            label = f"room {room_no}"
            door_x = rng.uniform(x0 + DOOR_W / 2 + 0.5, x1 - DOOR_W / 2 - 0.5)
            # hallway-side wall with a door gap
            b.add_wall((x0, wall_y), (door_x - DOOR_W / 2, wall_y), description=f"the wall of {label}", **wall)
            b.add_wall((door_x + DOOR_W / 2, wall_y), (x1, wall_y), description=f"the wall of {label}", **wall)
            b.add_box("door", (door_x + DOOR_W / 2 + 0.02, wall_y + (0.45 if side else -0.45)),
                      (0.04, 0.9, 2.0), color="brown", description=f"the open door of {label}",
                      attributes={"room": label})
            placer.mark((door_x + DOOR_W / 2 + 0.02, wall_y + (0.45 if side else -0.45)), (0.2, 1.0))
            placer.mark(((x0 + x1) / 2, wall_y), (x1 - x0, 0.4))
            if k > 0:
                b.add_wall((x0, ry0), (x0, ry1), description="the wall between rooms", **wall)
                placer.mark((x0, (ry0 + ry1) / 2), (0.4, ry1 - ry0))
            window_side = "south" if side == 0 else "north"
            wy = 0.0 if side == 0 else H
            b.add_box("window", ((x0 + x1) / 2, wy), (1.4, 0.2, 1.0), z0=1.0, color="cyan",
                      description=f"the window of {label}", attributes={"room": label})
            furnish_room(b, placer, rng, x0 + 0.1, ry0 + 0.1, x1 - 0.1, ry1 - 0.1,
                         (door_x, wall_y + (0.8 if side else -0.8)), window_side, label, people)
    # people: a standing person in the hallway, an injured person lying in a room, a walker
    c = pick(rng, CLOTHES)
    hx = rng.uniform(2.0, W - 2.0)
    b.add_person((hx, hall_y0 + 0.6), yaw=np.pi / 2, pose="standing", color=c,
                 description=f"the person in {c} standing in the hallway",
                 attributes={"relation": "in the hallway", "clothes": c})
    for _ in range(50):
        x, y = rng.uniform(1.0, W - 1.0), pick(rng, (rng.uniform(0.8, hall_y0 - 0.8), rng.uniform(hall_y1 + 0.8, H - 0.8)))
        yaw = rng.uniform(0, 2 * np.pi)
        if placer.try_place((x, y), (1.9, 0.7), yaw, margin=0.1):
            b.add_person((x, y), yaw=yaw, pose="lying", color="red",
                         description="the injured person lying on the floor",
                         attributes={"relation": "lying on the floor", "injured": True, "clothes": "red"})
            break
    hy = (hall_y0 + hall_y1) / 2 + 0.4
    b.add_person((0, 0), pose="standing", color="green",
                 motion=WaypointLoop([(1.5, hy), (W - 1.5, hy)], speed=float(rng.uniform(0.6, 1.2)),
                                     phase_m=float(rng.uniform(0, W))),
                 description="the person walking along the hallway",
                 attributes={"relation": "walking along the hallway", "clothes": "green"})
    return b.build()

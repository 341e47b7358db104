"""Triangle-mesh building blocks for the procedural worlds (trimesh primitives, world frame).

Frames and units: every function returns a :class:`trimesh.Trimesh` in metres. ``center`` / ``xy``
arguments are world-frame positions (z up, floor at z = 0); ``yaw`` is a rotation about +z in
radians. All meshes are closed (watertight) with outward normals, which the occupancy rasteriser
relies on for its inside test.
"""

from __future__ import annotations

import numpy as np
import trimesh


def _place(mesh: trimesh.Trimesh, xyz, yaw: float = 0.0) -> trimesh.Trimesh:
    T = trimesh.transformations.rotation_matrix(float(yaw), (0.0, 0.0, 1.0))
    T[:3, 3] = np.asarray(xyz, dtype=float)
    mesh.apply_transform(T)
    return mesh


def box(center, size, yaw: float = 0.0) -> trimesh.Trimesh:
    """Axis-aligned (before ``yaw``) box with its centre at ``center`` [3] and extents ``size`` [3] m."""
    return _place(trimesh.creation.box(extents=np.asarray(size, dtype=float)), center, yaw)


def box_on_floor(xy, size, yaw: float = 0.0, z0: float = 0.0) -> trimesh.Trimesh:
    """Box standing on height ``z0`` (bottom face at z0), centred at ``xy`` [2]."""
    return box((xy[0], xy[1], z0 + size[2] / 2.0), size, yaw)


def cylinder(xy, radius: float, height: float, z0: float = 0.0, sections: int = 16) -> trimesh.Trimesh:
    """Vertical cylinder of ``radius`` m from z0 to z0 + height, axis through ``xy``."""
    m = trimesh.creation.cylinder(radius=float(radius), height=float(height), sections=sections)
    return _place(m, (xy[0], xy[1], z0 + height / 2.0))


def cone(xy, radius: float, height: float, z0: float = 0.0, sections: int = 12) -> trimesh.Trimesh:
    """Upright cone with its base at z0 (a conifer crown)."""
    m = trimesh.creation.cone(radius=float(radius), height=float(height), sections=sections)
    return _place(m, (xy[0], xy[1], z0))


def sphere(center, radius: float, subdivisions: int = 1) -> trimesh.Trimesh:
    """Icosphere (``subdivisions`` 1 -> 80 faces) centred at ``center`` [3]."""
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=float(radius))
    return _place(m, center)


def merge(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Concatenate meshes (no boolean union: each part stays a closed shell)."""
    return trimesh.util.concatenate([m for m in meshes if m is not None and len(m.faces)])


def table(xy, size, yaw: float = 0.0, top_thickness: float = 0.04, leg: float = 0.05) -> trimesh.Trimesh:
    """Table/desk = a top slab on four legs, legs inset 0.08 m so the top edge overhangs.

    ``size`` = (length, depth, height) metres; the top's upper face is at z = height.
    """
    L, D, H = size
    parts = [box((0.0, 0.0, H - top_thickness / 2.0), (L, D, top_thickness))]
    inset = 0.08
    for sx in (-1, 1):
        for sy in (-1, 1):
            lx = sx * (L / 2.0 - inset - leg / 2.0)
            ly = sy * (D / 2.0 - inset - leg / 2.0)
            parts.append(box((lx, ly, (H - top_thickness) / 2.0), (leg, leg, H - top_thickness)))
    return _place(merge(parts), (xy[0], xy[1], 0.0), yaw)


def chair(xy, yaw: float = 0.0, seat: float = 0.45, width: float = 0.45) -> trimesh.Trimesh:
    """Chair facing +x of its own frame (seat on four legs plus a backrest at -x)."""
    t = 0.04
    parts = [box((0.0, 0.0, seat - t / 2.0), (width, width, t))]
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(box((sx * (width / 2 - 0.03), sy * (width / 2 - 0.03), (seat - t) / 2.0),
                             (0.035, 0.035, seat - t)))
    parts.append(box((-width / 2.0 + t / 2.0, 0.0, seat + 0.22), (t, width, 0.44)))
    return _place(merge(parts), (xy[0], xy[1], 0.0), yaw)


def shelf(xy, size, yaw: float = 0.0, levels: int = 4) -> trimesh.Trimesh:
    """Open shelf: two side panels, a back panel and ``levels`` boards. ``size`` = (length, depth, height)."""
    L, D, H = size
    t = 0.03
    parts = [box((0.0, -D / 2 + t / 2, H / 2), (L, t, H))]  # back
    for sx in (-1, 1):
        parts.append(box((sx * (L / 2 - t / 2), 0.0, H / 2), (t, D, H)))
    for k in range(levels):
        z = t / 2 + k * (H - t) / max(levels - 1, 1)
        parts.append(box((0.0, 0.0, z), (L - 2 * t, D, t)))
    return _place(merge(parts), (xy[0], xy[1], 0.0), yaw)


def bench(xy, yaw: float = 0.0, length: float = 1.6) -> trimesh.Trimesh:
    """Park bench: seat slab at 0.45 m on two block legs, plus a backrest."""
    parts = [box((0.0, 0.0, 0.43), (length, 0.45, 0.05))]
    for sx in (-1, 1):
        parts.append(box((sx * (length / 2 - 0.1), 0.0, 0.2), (0.08, 0.4, 0.4)))
    parts.append(box((0.0, -0.2, 0.7), (length, 0.05, 0.45)))
    return _place(merge(parts), (xy[0], xy[1], 0.0), yaw)


def tree(xy, height: float, trunk_radius: float, crown_radius: float, conifer: bool) -> trimesh.Trimesh:
    """Tree: cylinder trunk plus a cone (conifer) or sphere crown; the crown starts above 1.6 m."""
    trunk_h = max(1.8, height * (0.35 if conifer else 0.55))
    parts = [cylinder(xy, trunk_radius, trunk_h, sections=10)]
    if conifer:
        parts.append(cone(xy, crown_radius, height - trunk_h + 0.6, z0=trunk_h - 0.6))
    else:
        parts.append(sphere((xy[0], xy[1], trunk_h + crown_radius * 0.6), crown_radius))
    return merge(parts)


# --- people (articulated-looking: boxes, cylinders, spheres), local frame: feet at origin, facing +x ---

PERSON_POSES = ("standing", "sitting", "lying")
#: Skin tones (sRGB 0..255) of a person's head and bare forearms, light to dark; none of them is a named
#: colour of :data:`dearllava.sim.world.COLORS`, so a face is not drawn in a piece of furniture's colour.
SKIN_TONES = ((236, 188, 160), (214, 160, 120), (160, 110, 76), (98, 66, 48))
#: Trouser colours (sRGB): charcoal and dark denim.
TROUSER_COLOURS = ((52, 54, 60), (44, 56, 86))


def _person_parts(pose: str, s: float, height: float) -> list[tuple[trimesh.Trimesh, str]]:
    """The parts of :func:`person` with what each is drawn as: ``"clothes"``, ``"trousers"`` or ``"skin"``."""
    if pose == "standing":
        leg_h = 0.85 * s
        sleeve, forearm = [], []
        for y in (-0.26 * s, 0.26 * s):  # arms: a sleeve to the elbow, then the bare forearm and hand
            sleeve.append(box((0.0, y, leg_h + 0.42 * s), (0.1 * s, 0.09 * s, 0.3 * s)))
            forearm.append(box((0.0, y, leg_h + 0.12 * s), (0.1 * s, 0.09 * s, 0.3 * s)))
        return [
            (box((0.0, -0.1 * s, leg_h / 2), (0.14 * s, 0.13 * s, leg_h)), "trousers"),
            (box((0.0, 0.1 * s, leg_h / 2), (0.14 * s, 0.13 * s, leg_h)), "trousers"),
            (box((0.0, 0.0, leg_h + 0.3 * s), (0.24 * s, 0.42 * s, 0.6 * s)), "clothes"),
            *((m, "clothes") for m in sleeve), *((m, "skin") for m in forearm),
            (sphere((0.0, 0.0, height - 0.11 * s), 0.11 * s), "skin"),
        ]
    if pose == "sitting":
        seat = 0.45
        return [
            (box((0.22 * s, -0.1 * s, seat - 0.05), (0.45 * s, 0.14 * s, 0.13 * s)), "trousers"),  # thighs
            (box((0.22 * s, 0.1 * s, seat - 0.05), (0.45 * s, 0.14 * s, 0.13 * s)), "trousers"),
            (box((0.42 * s, -0.1 * s, (seat - 0.1) / 2), (0.12 * s, 0.12 * s, seat - 0.1)), "trousers"),  # shins
            (box((0.42 * s, 0.1 * s, (seat - 0.1) / 2), (0.12 * s, 0.12 * s, seat - 0.1)), "trousers"),
            (box((0.0, 0.0, seat + 0.3 * s), (0.24 * s, 0.42 * s, 0.6 * s)), "clothes"),  # torso
            (box((0.15 * s, -0.26 * s, seat + 0.3 * s), (0.35 * s, 0.09 * s, 0.1 * s)), "skin"),  # forearms
            (box((0.15 * s, 0.26 * s, seat + 0.3 * s), (0.35 * s, 0.09 * s, 0.1 * s)), "skin"),
            (sphere((0.0, 0.0, seat + 0.72 * s), 0.11 * s), "skin"),
        ]
    if pose == "lying":
        return [
            (box((-0.45 * s, -0.1 * s, 0.08), (0.85 * s, 0.14 * s, 0.14)), "trousers"),  # legs along -x
            (box((-0.45 * s, 0.1 * s, 0.08), (0.85 * s, 0.14 * s, 0.14)), "trousers"),
            (box((0.28 * s, 0.0, 0.12), (0.6 * s, 0.42 * s, 0.22)), "clothes"),  # torso
            (box((0.25 * s, -0.3 * s, 0.06), (0.55 * s, 0.09 * s, 0.1)), "clothes"),  # arms
            (box((0.25 * s, 0.3 * s, 0.06), (0.55 * s, 0.09 * s, 0.1)), "clothes"),
            (sphere((0.7 * s, 0.0, 0.12), 0.11 * s), "skin"),
        ]
    raise ValueError(f"unknown person pose {pose!r}; expected one of {PERSON_POSES}")


def person(pose: str = "standing", height: float = 1.75, clothes=None, skin=None, trousers=None) -> trimesh.Trimesh:
    """A person in their own frame (origin on the floor under the pelvis, facing +x).

    Sizes: ``standing`` ~``height`` tall (0.45 m wide); ``sitting`` seat height 0.45 m, top ~1.3 m;
    ``lying`` on the floor along +x, about ``height - 0.05`` long and ~0.3 m tall (injured person).

    Colours (sRGB 0..255 triples): with ``clothes`` given, the mesh carries per-face colours (trimesh face
    colours, kept by PLY export and drawn by the renderer): the shirt in ``clothes``, the head and the bare
    forearms in ``skin`` (default the first of :data:`SKIN_TONES`), the legs in ``trousers`` (default the first
    of :data:`TROUSER_COLOURS`). Without ``clothes`` the mesh has no colours of its own, and is drawn in its
    entity's one colour.
    """
    parts = _person_parts(pose, height / 1.75, height)
    if clothes is not None:
        colours = {"clothes": clothes, "skin": SKIN_TONES[0] if skin is None else skin,
                   "trousers": TROUSER_COLOURS[0] if trousers is None else trousers}
        for mesh, part in parts:
            mesh.visual.face_colors = np.array([*np.asarray(colours[part], dtype=np.uint8)[:3], 255], np.uint8)
    return merge([m for m, _ in parts])

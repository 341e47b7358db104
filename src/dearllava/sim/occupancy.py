"""Rasterise triangle meshes in a height band onto a boolean xy grid (world frame, metres).

A cell is occupied when, over the cell centre's vertical line, a surface lies within
``[z_min, z_max]`` (two vertical Embree ray casts), or the centre at ``z_min`` is inside a closed
component (first hit going up is the inside of a watertight shell), or a horizontal slice of the meshes
at one of several heights in the band crosses the cell (catches structures thinner than a cell, such as
chair legs, and the walls of open scanned meshes). Written by hand because trimesh's voxeliser fills
whole meshes and needs extra packages for 2-D polygon rasterisation.
"""

from __future__ import annotations

import numpy as np
import trimesh
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh


def watertight_faces(mesh: trimesh.Trimesh) -> np.ndarray:
    """``[F]`` bool: the face belongs to a connected component whose every edge has exactly two faces."""
    faces = np.asarray(mesh.faces)
    if len(faces) == 0:
        return np.zeros(0, dtype=bool)
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    edge_face = np.repeat(np.arange(len(faces)), 3)
    _, inverse, counts = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
    bad_face = np.zeros(len(faces), dtype=bool)
    bad_face[edge_face[counts[inverse.reshape(-1)] != 2]] = True
    labels = trimesh.graph.connected_component_labels(mesh.face_adjacency, node_count=len(faces))
    bad_label = np.zeros(labels.max() + 1, dtype=bool)
    bad_label[labels[bad_face]] = True
    return ~bad_label[labels]


def _slice_points(tri: np.ndarray, heights: np.ndarray, step: float) -> np.ndarray:
    """Points every ``step`` m along the segments where triangles ``[T, 3, 3]`` cross z = h planes."""
    out = []
    zmin, zmax = tri[:, :, 2].min(axis=1), tri[:, :, 2].max(axis=1)
    for h in heights:
        sel = (zmin < h) & (zmax > h)
        if not sel.any():
            continue
        t3 = tri[sel]
        d = t3[:, :, 2] - h
        a, b = t3, np.roll(t3, -1, axis=1)
        da, db = d, np.roll(d, -1, axis=1)
        cross = (da > 0) != (db > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(cross, da / (da - db), 0.0)
        p = a[:, :, :2] + t[:, :, None] * (b[:, :, :2] - a[:, :, :2])
        order = np.argsort(~cross, axis=1, kind="stable")[:, :2]  # the two crossing edges first
        rows = np.arange(len(p))[:, None]
        seg = p[rows, order]  # [S, 2, 2]
        valid = cross.sum(axis=1) == 2
        seg = seg[valid]
        if len(seg) == 0:
            continue
        length = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
        n = np.maximum(np.ceil(length / step).astype(np.int64), 1) + 1
        idx = np.repeat(np.arange(len(seg)), n)
        frac = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n - 1, n)
        out.append(seg[idx, 0] + frac[:, None] * (seg[idx, 1] - seg[idx, 0]))
    return np.concatenate(out) if out else np.zeros((0, 2))


def rasterize_meshes(meshes: list[trimesh.Trimesh], origin, resolution: float, shape: tuple[int, int],
                     z_min: float, z_max: float) -> np.ndarray:
    """Occupied cells ``[shape[0], shape[1]]`` (x index first) of ``meshes`` between ``z_min`` and ``z_max``.

    ``origin`` is the world xy of the corner of cell (0, 0); ``resolution`` metres per cell.
    """
    occ = np.zeros(shape, dtype=bool)
    meshes = [m for m in meshes if m is not None and len(m.faces)]
    if not meshes:
        return occ
    origin = np.asarray(origin, dtype=float)
    tri = np.concatenate([np.asarray(m.vertices)[np.asarray(m.faces)] for m in meshes])
    closed = np.concatenate([watertight_faces(m) for m in meshes])
    normals_z = np.concatenate([np.asarray(m.face_normals)[:, 2] for m in meshes])

    # Quick reject: only triangles whose z-range meets the band matter for the band tests, but the
    # inside test needs every closed shell spanning the band, so keep all triangles reaching z_min.
    keep = (tri[:, :, 2].max(axis=1) >= z_min)
    tri, closed, normals_z = tri[keep], closed[keep], normals_z[keep]
    if len(tri) == 0:
        return occ
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, tri.astype(np.float32))

    ii, jj = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    cx = origin[0] + (ii.ravel() + 0.5) * resolution
    cy = origin[1] + (jj.ravel() + 0.5) * resolution
    n = cx.size
    band = float(z_max - z_min)
    down_o = np.stack([cx, cy, np.full(n, z_max)], axis=1).astype(np.float32)
    down_d = np.tile(np.array([[0, 0, -1]], np.float32), (n, 1))
    hit_down = scene.run(down_o, down_d, dists=np.full(n, band, np.float32), output=1)["primID"] >= 0
    up_o = down_o.copy()
    up_o[:, 2] = z_min
    res = scene.run(up_o, -down_d, output=1)
    prim = res["primID"]
    has = prim >= 0
    hit_up = has & (res["tfar"] <= band)
    inside = np.zeros(n, dtype=bool)
    inside[has] = closed[prim[has]] & (normals_z[prim[has]] > 0)
    occ |= (hit_down | hit_up | inside).reshape(shape)

    heights = np.unique(np.concatenate([np.arange(z_min, z_max, 0.25), [z_max]])) + 1e-6
    pts = _slice_points(tri, heights, resolution / 2.0)
    if len(pts):
        ij = np.floor((pts - origin) / resolution).astype(np.int64)
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < shape[1])
        occ[ij[ok, 0], ij[ok, 1]] = True
    return occ

"""RGB-D pinhole camera by Embree ray casting (embreex) against a :class:`~dearllava.sim.world.World`.

Frames and units: poses are ``T_world_base`` 4x4 (world z up, metres); the camera sits at
``T_base_camera`` (optical frame: x right, y down, z forward). Depth images are float32 metres along the
optical z axis (not the ray length), 0 where a ray hits nothing (or drops out under noise).

Speed: the per-pixel ray directions are precomputed with optical z = 1, so Embree's hit parameter
``tfar`` *is* the optical depth; the static scene is built once; walking people are cast as a second
small scene, only for the pixels inside their projected bounding box. Everything is vectorised numpy.

Per-frame overhead on top of the Embree calls is kept small: the image is cast and shaded in blocks of
rows (~16k rays, cache-sized); all rays share one origin row (a stride-0 view, nothing to fill); gathers
use ``np.take(mode="wrap")`` straight into the output images; and those images are recycled between
frames when the caller no longer holds the previous frame (see :meth:`Renderer._buffer`), which saves
the page faults of fresh multi-MB allocations. Outputs are bit-identical to a whole-image cast.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh
from numpy.lib.stride_tricks import as_strided

from dearllava.errors import ConfigError
from dearllava.geometry.camera import IPLANNER_SIM_CAMERA, PinholeCamera
from dearllava.geometry.frames import camera_mount

DEFAULT_CAMERA_HEIGHT_M = 0.5
DEFAULT_CAMERA_TILT_RAD = 0.0
SKY_RGB = (170, 200, 230)
LIGHT_DIR = np.array([0.4, 0.3, 0.866], dtype=np.float32) / np.linalg.norm([0.4, 0.3, 0.866])
_SHADE_LEVELS = 32
_DEPTH_BINS = 128
_DEPTH_BIN_M = 0.25
_PER_FACE_LUT_BYTES = 32 * 2**20
_BLOCK_RAYS = 16384
_MISS = np.float32(1e37)  # Embree's tfar for rays that hit nothing
_MISS_TEST = np.float32(1e30)


@dataclass
class StereoNoise:
    """Stereo-like depth noise: Gaussian with std ``std_at_1m * z**2`` metres, plus random dropouts.

    Defaults follow a typical active stereo camera (RealSense D435-like: ~5 mm at 1 m, ~12 cm at 5 m).
    ``dropout`` is the fraction of valid pixels set to 0; ``seed`` seeds the generator.
    """

    std_at_1m: float = 0.005
    dropout: float = 0.02
    seed: int = 0

    def __post_init__(self) -> None:
        if self.std_at_1m < 0 or not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"bad StereoNoise: std_at_1m={self.std_at_1m}, dropout={self.dropout}")
        self._rng = np.random.default_rng(self.seed)

    def apply(self, depth: np.ndarray) -> np.ndarray:
        """Noisy copy of ``depth`` [H, W] metres (0 stays 0; never negative)."""
        valid = depth > 0
        noisy = depth + self._rng.standard_normal(depth.shape).astype(np.float32) * (
            self.std_at_1m * depth * depth)
        noisy = np.where(valid, np.maximum(noisy, 1e-3), 0.0).astype(np.float32)
        if self.dropout > 0:
            noisy[self._rng.random(depth.shape) < self.dropout] = 0.0
        return noisy


@dataclass
class Frame:
    """One rendered view. ``depth`` [H, W] float32 m (optical z, 0 = none); ``rgb`` [H, W, 3] uint8;
    ``instance`` [H, W] int32 entity id (0 = none); ``class_id`` [H, W] int16 (index into
    ``world.class_names``, 0 = background). ``rgb``/``instance``/``class_id`` are None when not requested."""

    depth: np.ndarray
    rgb: np.ndarray | None = None
    instance: np.ndarray | None = None
    class_id: np.ndarray | None = None

    def depth_mm(self) -> np.ndarray:
        """iPlanner's uint16 millimetre depth (0 = none; saturates at 65.535 m)."""
        return np.clip(np.round(self.depth * 1000.0), 0, 65535).astype(np.uint16)


def face_rgb(mesh, color) -> np.ndarray:
    """``[F, 3]`` float32 sRGB 0..255 of each face: the mesh's own face colours where it carries them (trimesh
    colour visuals of kind ``"face"``: a person's skin and clothes, a PLY written with face colours), else the
    entity's one ``color`` on every face (vertex colours and textures are not drawn)."""
    visual = getattr(mesh, "visual", None)
    if getattr(visual, "kind", None) == "face":
        return np.asarray(visual.face_colors, np.float32)[:, :3]
    return np.tile(np.asarray(color, np.float32), (len(mesh.faces), 1))


def _face_tables(entity_meshes, class_index, mesh_colours: bool = False):
    """Per-face lookup arrays of several entities flattened into one triangle list."""
    tris, inst, cls, col, nrm = [], [np.zeros(0, np.int32)], [np.zeros(0, np.int16)], [np.zeros((0, 3), np.float32)], []
    for e, mesh in entity_meshes:
        f = len(mesh.faces)
        if f == 0:
            continue
        tris.append(np.asarray(mesh.vertices, dtype=np.float32)[np.asarray(mesh.faces)])
        nrm.append(np.asarray(mesh.face_normals, dtype=np.float32))
        inst.append(np.full(f, e.id, np.int32))
        cls.append(np.full(f, class_index[e.cls], np.int16))
        col.append(face_rgb(mesh, e.color) if mesh_colours else np.tile(np.asarray(e.color, np.float32), (f, 1)))
    tri = np.concatenate(tris) if tris else np.zeros((0, 3, 3), np.float32)
    normals = np.concatenate(nrm) if nrm else np.zeros((0, 3), np.float32)
    return tri, normals, np.concatenate(inst), np.concatenate(cls), np.concatenate(col)


def _scene(triangles):
    if len(triangles) == 0:
        return None
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray(triangles, dtype=np.float32))
    return scene


class Renderer:
    """Ray-casting RGB-D camera on a robot.

    Args:
        world: the :class:`~dearllava.sim.world.World` (static scene built once here).
        camera: intrinsics (default iPlanner's simulated camera, 640x360, f = 205.47).
        T_base_camera: 4x4 mounting; default ``camera_mount(0.5 m, tilt 0)``.
        noise: optional :class:`StereoNoise` applied to depth.
        ambient: RGB shading floor (fraction of the object colour a face turned away from the light keeps).
        attenuation_m: depth (m) at which the light falls to half (RGB only; depths past 32 m shade as 32 m).
        mesh_colours: draw each mesh's own face colours where it carries them (:func:`face_rgb`: a person's
            skin, shirt and trousers; a PLY with face colours) instead of its entity's one colour. Off by
            default: every shipped adapter and figure was made on one colour per entity.
    """

    def __init__(self, world, camera: PinholeCamera = IPLANNER_SIM_CAMERA, T_base_camera=None,
                 noise: StereoNoise | None = None, ambient: float = 0.3, attenuation_m: float = 25.0,
                 mesh_colours: bool = False):
        self.world = world
        self.camera = camera
        self.T_base_camera = (camera_mount(DEFAULT_CAMERA_HEIGHT_M, DEFAULT_CAMERA_TILT_RAD)
                              if T_base_camera is None else np.asarray(T_base_camera, dtype=float))
        self.noise = noise
        self.ambient = float(ambient)
        self.attenuation_m = float(attenuation_m)
        self._class_index = {c: i for i, c in enumerate(world.class_names)}
        self._dynamic = world.dynamic_entities
        self.mesh_colours = bool(mesh_colours)
        s_tri, s_nrm, s_inst, s_cls, s_col = _face_tables([(e, e.mesh) for e in world.static_entities],
                                                          self._class_index, self.mesh_colours)
        d_tri, d_nrm, d_inst, d_cls, d_col = _face_tables([(e, e.mesh) for e in self._dynamic],
                                                          self._class_index, self.mesh_colours)
        self._scene = _scene(s_tri)
        self._n_static = len(s_tri)
        # Lookup tables over [static faces, dynamic faces, "no hit"]: a hit's row is its static primID,
        # or n_static + its dynamic primID; -1 (no hit) picks the last row.
        self._instance = np.concatenate([s_inst, d_inst, [0]]).astype(np.int32)
        self._class_id = np.concatenate([s_cls, d_cls, [0]]).astype(np.int16)
        colors = np.concatenate([s_col, d_col, np.asarray([SKY_RGB], np.float32)])
        # RGB by table look-up, which costs a few gathers per pixel instead of float maths:
        # shade = Lambertian |n . L| of the face normal (fixed light direction, two-sided, plus ambient)
        # times distance attenuation 1 / (1 + (depth / attenuation_m)^2). The uint8 table is indexed by
        # [colour, face shade level, depth bin]; each face stores the start row of its block.
        palette, color_index = np.unique(colors, axis=0, return_inverse=True)
        self._color_index = color_index.reshape(-1).astype(np.int32)
        shade_lv = (np.arange(_SHADE_LEVELS, dtype=np.float32) + 0.5) / _SHADE_LEVELS
        depth_c = (np.arange(_DEPTH_BINS, dtype=np.float32) + 0.5) * _DEPTH_BIN_M
        att = 1.0 / (1.0 + (depth_c / self.attenuation_m) ** 2)
        lut = palette[:, None, None, :] * (shade_lv[None, :, None, None] * att[None, None, :, None])
        lut[color_index.reshape(-1)[-1]] = palette[color_index.reshape(-1)[-1]]  # sky: unshaded
        self._lut = np.clip(np.round(lut), 0, 255).astype(np.uint8).reshape(-1, 3)
        self._face_rows = np.empty(len(colors), np.int32)
        self._n_faces = len(s_tri) + len(d_tri)
        self._set_face_rows(slice(0, len(s_tri)), s_nrm)
        self._set_face_rows(slice(len(s_tri), self._n_faces), d_nrm)
        self._face_rows[-1] = self._color_index[-1] * _SHADE_LEVELS * _DEPTH_BINS
        # With moderate face counts, expand the table per face ([faces + 1, depth bins] rows, <= 32 MB)
        # so a pixel's row is just prim * bins + bin (no per-pixel gather of the face's block).
        self._per_face = (self._n_faces + 1) * _DEPTH_BINS * 3 <= _PER_FACE_LUT_BYTES
        if self._per_face:
            self._face_lut = self._lut.reshape(-1, _DEPTH_BINS, 3)[self._face_rows // _DEPTH_BINS].reshape(-1, 3)
        rays = camera.pixel_rays().reshape(-1, 3).astype(np.float32)
        self._rays_cam = rays
        grid = rays.reshape(camera.height, camera.width, 3)
        self._col_u = np.ascontiguousarray(grid[0, :, 0])  # [W] optical x / z per image column
        self._row_v = np.ascontiguousarray(grid[:, 0, 1])  # [H] optical y / z per image row
        self._n = rays.shape[0]
        # The image is cast in blocks of whole rows (~16k rays): each block's rays, Embree outputs and
        # look-ups stay in cache, and Embree's per-call output arrays are small enough to be recycled by
        # the allocator instead of page-faulted in afresh (one 230k-ray call is ~10% slower than 15 blocks).
        self._block_rows = max(1, min(camera.height, _BLOCK_RAYS // camera.width))
        nb = self._block_rows * camera.width
        self._tmp = np.empty(nb, np.float32)
        self._lut_row = np.empty(nb, np.int32)
        self._lut_row2 = np.empty(nb, np.int32)
        self._miss = np.empty(nb, bool)
        self._row = np.empty(self._n, np.int32)  # primID per pixel, -1 = no hit (internal scratch)
        # Origins: every ray starts at the camera centre, so [N, 3] is a stride-0 view of one row (embreex
        # reads rows through the buffer's strides; it needs a writable buffer, hence as_strided, never
        # written through).
        self._origin_row = np.zeros((1, 3), np.float32)
        self._origins = as_strided(self._origin_row, shape=(self._n, 3), strides=(0, 4), writeable=True)
        # A block's directions are stored planar ([3, n]: all x, then all y, then all z) so each component
        # is written in one contiguous pass; embreex reads them through the [n, 3] view's strides.
        self._dirs_planar = np.empty((3, nb), np.float32)
        self._buffers: dict[str, np.ndarray] = {}
        self._free_refs: int | None = None

    def _set_face_rows(self, sl, normals) -> None:
        lam = self.ambient + (1.0 - self.ambient) * np.abs(normals @ LIGHT_DIR)
        q = np.clip((lam * _SHADE_LEVELS).astype(np.int32), 0, _SHADE_LEVELS - 1)
        self._face_rows[sl] = (self._color_index[sl] * _SHADE_LEVELS + q) * _DEPTH_BINS

    def _buffer(self, name: str, shape, dtype) -> np.ndarray:
        """An output array for this frame: last frame's one when nobody else holds it any more, else new.

        A returned image the caller keeps (directly, through a view, or through anything built on its
        buffer, e.g. ``torch.from_numpy``) holds a reference to the array, so it is never overwritten;
        when the caller has dropped it, reusing it saves the page faults of a fresh multi-MB allocation.
        How many references "only this cache" amounts to depends on the interpreter (e.g. how locals
        and call arguments are counted), so it is calibrated once on a probe array held by the cache
        alone and measured through the same function (:meth:`_cached_refs`).
        """
        if self._free_refs is None:
            self._buffers["_probe"] = np.empty(1)
            self._free_refs = self._cached_refs("_probe")
            del self._buffers["_probe"]
        buf = self._buffers.get(name)
        if buf is None or self._cached_refs(name) > self._free_refs:
            buf = self._buffers[name] = np.empty(shape, dtype)
        return buf

    def _cached_refs(self, name: str) -> int:
        buf = self._buffers[name]
        return sys.getrefcount(buf)

    def T_world_camera(self, T_world_base) -> np.ndarray:
        return np.asarray(T_world_base, dtype=float) @ self.T_base_camera

    def _dynamic_pixels(self, T_wc, meshes):
        """Flat pixel indices covered by the projected bounding boxes of the dynamic meshes."""
        H, W = self.camera.height, self.camera.width
        T_cw = np.linalg.inv(T_wc)
        sel = []
        for m in meshes:
            corners = np.array(np.meshgrid(*m.bounds.T, indexing="ij")).reshape(3, -1).T
            pc = corners @ T_cw[:3, :3].T + T_cw[:3, 3]
            if (pc[:, 2] <= 0.05).all():
                continue
            if (pc[:, 2] <= 0.05).any():  # straddles the camera plane: cast the whole image
                return np.arange(self._n)
            uv, _ = self.camera.project(pc)
            u0, v0 = np.floor(uv.min(axis=0)).astype(int) - 1
            u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + 1
            u0, u1, v0, v1 = max(u0, 0), min(u1, W - 1), max(v0, 0), min(v1, H - 1)
            if u0 > u1 or v0 > v1:
                continue
            vv, uu = np.mgrid[v0:v1 + 1, u0:u1 + 1]
            sel.append((vv * W + uu).ravel())
        if not sel:
            return np.zeros(0, np.int64)
        return np.unique(np.concatenate(sel))

    def _block_dirs(self, R, h0: int, h1: int) -> np.ndarray:
        """World-frame ray directions [n, 3] float32 of image rows h0:h1 (optical z = 1), for rotation R."""
        W = self.camera.width
        d3 = self._dirs_planar[:, : (h1 - h0) * W].reshape(3, h1 - h0, W)
        # dirs = R @ [u, v, 1] per pixel. u depends only on the image column and v only on the row, so
        # each component is an outer sum a[h] + b[w]: one broadcast add per component. (np.matmul goes
        # through multi-threaded BLAS, ~100x slower when the CPU is shared with other processes.)
        for k in range(3):
            np.add((self._row_v[h0:h1] * R[k, 1] + R[k, 2])[:, None], (self._col_u * R[k, 0])[None, :],
                   out=d3[k])
        return d3.reshape(3, -1).T

    def _pixel_dirs(self, R, pix) -> np.ndarray:
        """Contiguous world-frame directions [len(pix), 3] float32 of flat pixel indices ``pix``: the same
        float32 operations, in the same order, as :meth:`_block_dirs` (so the same bits)."""
        v, u = self._row_v[pix // self.camera.width], self._col_u[pix % self.camera.width]
        return np.stack([(v * R[k, 1] + R[k, 2]) + u * R[k, 0] for k in range(3)], axis=1)

    def rays(self, T_world_base) -> tuple[np.ndarray, np.ndarray]:
        """The rays :meth:`render` casts from the robot pose ``T_world_base``: contiguous float32
        ``(origins [N, 3], directions [N, 3])`` in the world frame (metres; directions have optical z = 1),
        pixel order row-major (N = height * width)."""
        T_wc = self.T_world_camera(T_world_base)
        R = T_wc[:3, :3].astype(np.float32)
        dirs = np.concatenate([self._block_dirs(R, h0, min(h0 + self._block_rows, self.camera.height))
                               for h0 in range(0, self.camera.height, self._block_rows)])
        return np.ascontiguousarray(np.broadcast_to(T_wc[:3, 3].astype(np.float32), dirs.shape)), dirs

    def render(self, T_world_base, time_s: float = 0.0, rgb: bool = True, labels: bool = True) -> Frame:
        """Render the view from the robot pose ``T_world_base`` (4x4, world frame) at ``time_s`` seconds.

        Returns a :class:`Frame`; ``rgb=False`` / ``labels=False`` skip those images (faster).
        """
        T_wc = self.T_world_camera(T_world_base)
        R = T_wc[:3, :3].astype(np.float32)
        self._origin_row[0] = T_wc[:3, 3]
        H, W = self.camera.height, self.camera.width
        depth_only = not (rgb or labels)
        # Embree writes the hit distances into the array passed as ``dists`` (its initial tfar).
        t = self._buffer("depth", self._n, np.float32)
        t.fill(_MISS)
        row = None if depth_only else self._row
        out = {}
        if labels:
            out["instance"] = self._buffer("instance", self._n, np.int32)
            out["class_id"] = self._buffer("class_id", self._n, np.int16)
        if rgb:
            out["rgb"] = self._buffer("rgb", (self._n, 3), np.uint8)
        if row is not None and self._scene is None:
            row.fill(-1)
        blocks = [slice(h0 * W, min(h0 + self._block_rows, H) * W) for h0 in range(0, H, self._block_rows)]
        for sl in blocks:
            if self._scene is not None:
                o, d = self._origins[sl], self._block_dirs(R, sl.start // W, sl.stop // W)
                if depth_only:  # Embree's DISTANCE query: tfar only, cheaper than a full hit record
                    self._scene.run(o, d, dists=t[sl], query="DISTANCE")
                else:
                    row[sl] = self._scene.run(o, d, dists=t[sl], output=1)["primID"]
            if not self._dynamic:  # finish the block while its data is in cache
                self._shade(sl, t, row, out)
        if self._dynamic:
            t, row = self._cast_dynamic(T_wc, R, time_s, t, row)
            for sl in blocks:
                self._shade(sl, t, row, out)
        depth = t.reshape(H, W)
        frame = Frame(depth=self.noise.apply(depth) if self.noise is not None else depth)
        if labels:
            frame.instance, frame.class_id = out["instance"].reshape(H, W), out["class_id"].reshape(H, W)
        if rgb:
            frame.rgb = out["rgb"].reshape(H, W, 3)
        return frame

    def _shade(self, sl: slice, t, row, out: dict) -> None:
        """For the pixels ``sl``: zero the depth of misses (in place) and fill the requested ``out`` images."""
        n = sl.stop - sl.start
        miss, tb = self._miss[:n], t[sl]
        if row is None:
            np.greater_equal(tb, _MISS_TEST, out=miss)
        else:
            rb = row[sl]
            np.less(rb, 0, out=miss)
        np.copyto(tb, np.float32(0.0), where=miss)
        # np.take is several times faster than fancy indexing for these gathers; row -1 = "no hit" (the
        # last table row). mode="wrap" maps -1 the same way as the default and lets take write straight
        # into ``out`` (mode="raise" gathers into a temporary first); rows are always in [-1, table size).
        if "instance" in out:
            np.take(self._instance, rb, out=out["instance"][sl], mode="wrap")
            np.take(self._class_id, rb, out=out["class_id"][sl], mode="wrap")
        if "rgb" in out:
            # LUT row = face block start + depth bin; scratch buffers avoid per-frame temporaries.
            lut_row, lut_row2, tmp = self._lut_row[:n], self._lut_row2[:n], self._tmp[:n]
            np.minimum(tb, np.float32(_DEPTH_BINS * _DEPTH_BIN_M - 1e-3), out=tmp)
            np.multiply(tmp, np.float32(1.0 / _DEPTH_BIN_M), out=lut_row, casting="unsafe")
            if self._per_face:  # row -1 (no hit) wraps to the last block = sky
                np.multiply(rb, _DEPTH_BINS, out=lut_row2)
                lut = self._face_lut
            else:
                np.take(self._face_rows, rb, out=lut_row2, mode="wrap")
                lut = self._lut
            lut_row += lut_row2
            np.take(lut, lut_row, axis=0, out=out["rgb"][sl], mode="wrap")

    def _cast_dynamic(self, T_wc, R, time_s, t, row):
        """Cast the walking people (a small scene per frame) for the pixels their boxes cover; merge the
        closer hits into ``t`` / ``row`` (in place: both are this frame's buffers)."""
        meshes = [e.mesh_at(time_s) for e in self._dynamic]
        tri = np.concatenate([np.asarray(m.vertices, np.float32)[np.asarray(m.faces)] for m in meshes])
        sl = slice(self._n_static, self._n_faces)
        self._set_face_rows(sl, np.concatenate([np.asarray(m.face_normals, np.float32) for m in meshes]))
        if self._per_face:
            blocks = self._lut.reshape(-1, _DEPTH_BINS, 3)[self._face_rows[sl] // _DEPTH_BINS]
            self._face_lut.reshape(-1, _DEPTH_BINS, 3)[sl] = blocks
        pix = self._dynamic_pixels(T_wc, meshes)
        if len(pix) == 0:
            return t, row
        scene = _scene(tri)
        o, d = np.ascontiguousarray(self._origins[pix]), self._pixel_dirs(R, pix)
        if row is None:  # depth only
            td = scene.run(o, d, query="DISTANCE")
            t[pix] = np.minimum(t[pix], td)
            return t, None
        r = scene.run(o, d, output=1)
        closer = (r["primID"] >= 0) & ((row[pix] < 0) | (r["tfar"] < t[pix]))
        if closer.any():
            t[pix[closer]] = r["tfar"][closer]
            row[pix[closer]] = self._n_static + r["primID"][closer]
        return t, row

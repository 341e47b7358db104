"""Renderer against analytic depth of known boxes/planes (world frame, metres)."""

import numpy as np
import pytest

from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
from dearllava.geometry.frames import camera_mount, se2_to_matrix
from dearllava.sim.camera import Renderer, StereoNoise
from dearllava.sim.world import WaypointLoop, WorldBuilder

F, CX, CY = 205.47, 320.5, 180.5


def wall_world(colors=("red", "red")):
    b = WorldBuilder("wall", ((-1, -10), (10, 10)))
    left = b.add_box("wall", (5.1, 5.0), (0.2, 10.0, 3.0), color=colors[0])   # y in [0, 10]
    right = b.add_box("box", (5.1, -5.0), (0.2, 10.0, 3.0), color=colors[1])  # y in [-10, 0]
    return b.build(), left, right


def test_depth_is_optical_z_of_wall_and_floor():
    world, left, right = wall_world()
    frame = Renderer(world).render(se2_to_matrix(0.0, 0.0, 0.0))
    assert frame.depth.shape == (360, 640) and frame.depth.dtype == np.float32
    # Wall face at x = 5.0: optical depth is 5 for every pixel on it (not the ray length).
    assert abs(frame.depth[180, 320] - 5.0) < 1e-4
    assert abs(frame.depth[150, 100] - 5.0) < 1e-4
    assert frame.instance[150, 100] == left.id  # left image half sees y > 0
    assert frame.instance[150, 600] == right.id
    # Floor (z = 0) seen from 0.5 m: depth = h * fy / (v - cy) for pixel rows below the horizon.
    v = 300
    expected = 0.5 * F / (v - CY)
    assert abs(frame.depth[v, 320] - expected) < 1e-4
    assert frame.class_id[v, 320] == world.class_id("floor")
    assert frame.class_id[180, 320] in (world.class_id("wall"), world.class_id("box"))


def test_tilted_camera_plane_depth():
    world, left, _ = wall_world()
    tilt = 0.2
    T_bc = camera_mount(0.5, tilt)
    frame = Renderer(world, T_base_camera=T_bc).render(se2_to_matrix(0.0, 0.0, 0.0))
    # Wall plane x = 5 in camera coords: point = c + t * (R @ [u', v', 1]) with x = 5.
    u, v = 100, 60
    ray = T_bc[:3, :3] @ np.array([(u - CX) / F, (v - CY) / F, 1.0])
    t = (5.0 - T_bc[0, 3]) / ray[0]
    assert abs(frame.depth[v, u] - t) < 1e-4
    assert frame.instance[v, u] == left.id


def test_rgb_differs_between_colours_at_same_depth_and_sky_has_no_depth():
    world, _, _ = wall_world(("red", "blue"))
    frame = Renderer(world).render(se2_to_matrix(0.0, 0.0, 0.0))
    a, b = frame.rgb[150, 100].astype(int), frame.rgb[150, 540].astype(int)
    assert abs(frame.depth[150, 100] - frame.depth[150, 540]) < 1e-4
    assert a[0] > a[2] + 50 and b[2] > b[0] + 50  # red vs blue
    # Facing away from the wall, the upper half is sky: depth 0, instance 0.
    back = Renderer(world).render(se2_to_matrix(0.0, 0.0, np.pi))
    assert back.depth[10, 320] == 0.0 and back.instance[10, 320] == 0


def test_depth_only_matches_full_render_and_scaled_camera():
    world, _, _ = wall_world()
    T = se2_to_matrix(1.0, 2.0, 0.3)
    r = Renderer(world)
    full, fast = r.render(T), r.render(T, rgb=False, labels=False)
    np.testing.assert_array_equal(full.depth, fast.depth)
    assert fast.rgb is None
    small = Renderer(world, camera=IPLANNER_SIM_CAMERA.resized(160, 90)).render(T)
    assert small.depth.shape == (90, 160)
    assert abs(np.median(small.depth[40:50, 75:85]) - np.median(full.depth[160:200, 300:340])) < 0.1


def test_walking_person_is_seen_at_new_position():
    b = WorldBuilder("ped", ((-1, -10), (20, 10)))
    person = b.add_person((0, 0), motion=WaypointLoop([(4.0, -3.0), (4.0, 3.0)], speed=1.0), color="orange")
    world = b.build()
    r = Renderer(world)
    T = se2_to_matrix(0.0, 0.0, 0.0)
    f0, f3 = r.render(T, time_s=0.0), r.render(T, time_s=3.0)  # at y=-3 (right), then y=0 (centre)
    assert (f0.instance == person.id).any() and (f3.instance == person.id).any()
    u0 = np.nonzero((f0.instance == person.id).any(axis=0))[0].mean()
    u3 = np.nonzero((f3.instance == person.id).any(axis=0))[0].mean()
    assert abs(u0 - (CX + F * 3.0 / 4.0)) < 25 and abs(u3 - CX) < 20
    # walking along +y, the person's side faces the camera: legs' near faces at x = 4 - 0.1 - 0.065
    assert abs(f3.depth[200, 320] - 3.835) < 0.02
    fd = r.render(T, time_s=3.0, rgb=False, labels=False)
    np.testing.assert_array_equal(fd.depth, f3.depth)


def test_stereo_noise_grows_with_distance_and_is_seeded():
    depth = np.tile(np.array([1.0, 5.0], np.float32), (200, 200))
    n1 = StereoNoise(std_at_1m=0.01, dropout=0.05, seed=1).apply(depth)
    n2 = StereoNoise(std_at_1m=0.01, dropout=0.05, seed=1).apply(depth)
    np.testing.assert_array_equal(n1, n2)
    valid = n1 > 0
    assert 0.03 < 1 - valid.mean() < 0.07
    err_near = np.std((n1 - depth)[:, 0::2][valid[:, 0::2]])
    err_far = np.std((n1 - depth)[:, 1::2][valid[:, 1::2]])
    assert err_near == pytest.approx(0.01, rel=0.15) and err_far == pytest.approx(0.25, rel=0.15)


def _reference_frame(r, T):
    """Straightforward per-pixel reference: one whole-image Embree call on full contiguous rays, fancy
    indexing into per-face tables, and RGB from the shading formula (float32, same order as the LUT)."""
    from dearllava.sim.camera import _DEPTH_BIN_M, _DEPTH_BINS, _SHADE_LEVELS, LIGHT_DIR, SKY_RGB
    T_wc = r.T_world_camera(T)
    R = T_wc[:3, :3].astype(np.float32)
    H, W = r.camera.height, r.camera.width
    v = np.repeat(r._row_v, W)
    u = np.tile(r._col_u, H)
    dirs = np.stack([(v * R[k, 1] + R[k, 2]) + u * R[k, 0] for k in range(3)], axis=1)
    origins = np.tile(T_wc[:3, 3].astype(np.float32), (H * W, 1))
    res = r._scene.run(origins, dirs, output=1)
    prim, hit = res["primID"], res["primID"] >= 0
    depth = np.where(hit, res["tfar"], np.float32(0.0)).astype(np.float32)
    faces = [(e, f) for e in r.world.static_entities for f in range(len(e.mesh.faces))]
    inst = np.array([e.id for e, _ in faces], np.int32)
    cls = np.array([r.world.class_id(e.cls) for e, _ in faces], np.int16)
    normals = np.concatenate([np.asarray(e.mesh.face_normals, np.float32) for e in r.world.static_entities])
    colors = np.array([e.color for e, _ in faces], np.float32)
    lam = r.ambient + (1.0 - r.ambient) * np.abs(normals @ LIGHT_DIR)
    q = np.clip((lam * _SHADE_LEVELS).astype(np.int32), 0, _SHADE_LEVELS - 1)
    shade = (q.astype(np.float32) + 0.5) / _SHADE_LEVELS
    bins = (np.minimum(depth, np.float32(_DEPTH_BINS * _DEPTH_BIN_M - 1e-3)) * np.float32(1 / _DEPTH_BIN_M)).astype(int)
    depth_c = (bins.astype(np.float32) + 0.5) * _DEPTH_BIN_M
    att = 1.0 / (1.0 + (depth_c / r.attenuation_m) ** 2)
    p = np.where(hit, prim, 0)
    rgb = np.clip(np.round(colors[p] * (shade[p] * att)[:, None]), 0, 255).astype(np.uint8)
    rgb[~hit] = SKY_RGB
    return (depth.reshape(H, W), rgb.reshape(H, W, 3), np.where(hit, inst[p], 0).reshape(H, W),
            np.where(hit, cls[p], 0).astype(np.int16).reshape(H, W))


def test_block_wise_render_equals_straightforward_reference_and_keeps_held_frames():
    b = WorldBuilder("ref", ((-10, -10), (10, 10)))
    b.add_box("wall", (5.1, 1.0), (0.2, 6.0, 3.0), color="red")
    b.add_box("box", (2.0, -2.0), (1.0, 1.0, 0.7), color="blue")
    b.add_box("box", (-3.0, 4.0), (2.0, 0.5, 1.5), color="green")
    world = b.build()
    r = Renderer(world)
    assert r.camera.height % r._block_rows != 0  # several blocks and a partial last one
    poses = [se2_to_matrix(0.0, 0.0, 0.3), se2_to_matrix(-1.0, 1.0, 2.5)]
    first = r.render(poses[0])
    kept = {k: getattr(first, k).copy() for k in ("depth", "rgb", "instance", "class_id")}
    for T in poses:
        got = r.render(T)
        ref = _reference_frame(r, T)
        for name, want in zip(("depth", "rgb", "instance", "class_id"), ref):
            arr = getattr(got, name)
            assert arr.dtype == want.dtype and arr.shape == want.shape, name
            np.testing.assert_array_equal(arr, want, err_msg=name)
        np.testing.assert_array_equal(r.render(T, rgb=False, labels=False).depth, ref[0])
    assert (first.instance > 0).any() and (first.depth == 0).any()  # both hits and sky in view
    for k, v in kept.items():  # later renders never overwrite a frame the caller still holds
        np.testing.assert_array_equal(getattr(first, k), v, err_msg=k)
    o, d = r.rays(poses[1])
    assert o.shape == d.shape == (r.camera.height * r.camera.width, 3) and o.flags.c_contiguous


def _person_rows(frame, pid):
    rows = np.nonzero((frame.instance == pid).any(axis=1))[0]
    return rows.min(), rows.max()


def test_people_drawn_with_skin_shirt_and_trousers_only_with_mesh_colours(tmp_path):
    from dearllava.sim.primitives import SKIN_TONES
    from dearllava.sim.worldio import export_world, load_world

    b = WorldBuilder("people", ((-1, -5), (10, 5)))
    person = b.add_person((3.0, 0.0), yaw=np.pi, color="blue", skin=SKIN_TONES[1])
    world = b.build()
    T = se2_to_matrix(0.0, 0.0, 0.0)
    flat = Renderer(world).render(T)
    detail = Renderer(world, mesh_colours=True).render(T)
    np.testing.assert_array_equal(flat.depth, detail.depth)  # colours only: the geometry is the same
    np.testing.assert_array_equal(flat.instance, detail.instance)
    top, bottom = _person_rows(detail, person.id)
    height = bottom - top
    head = detail.rgb[top + 2: top + height // 12, 300:341][detail.instance[top + 2: top + height // 12, 300:341]
                                                             == person.id].astype(int)
    shirt = detail.rgb[top + height // 4, 320].astype(int)
    legs = detail.rgb[top + 3 * height // 4, 305:336][detail.instance[top + 3 * height // 4, 305:336]
                                                      == person.id].astype(int)
    # skin (shaded): red above green above blue, red over 1.4 times blue
    assert len(head) and (head[:, 0] > head[:, 1]).all() and (head[:, 1] > head[:, 2]).all()
    assert (head[:, 0] > 1.4 * head[:, 2]).all()
    assert shirt[2] > 2 * shirt[0]  # the named colour ("person in blue") is the shirt's
    assert len(legs) and (legs.max(axis=1) < 90).all()  # dark trousers
    # one colour per entity without the flag: the head is drawn in the shirt's blue
    head_flat = flat.rgb[top + 2: top + height // 12, 300:341][flat.instance[top + 2: top + height // 12, 300:341]
                                                                == person.id].astype(int)
    assert len(head_flat) and (head_flat[:, 2] > 2 * head_flat[:, 0]).all()
    # the colours travel with the world's PLY meshes
    again = load_world(export_world(world, tmp_path / "w"))
    np.testing.assert_array_equal(Renderer(again, mesh_colours=True).render(T).rgb, detail.rgb)

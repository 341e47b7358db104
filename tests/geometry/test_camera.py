import numpy as np
import pytest

from dearllava.errors import DataFormatError
from dearllava.geometry.camera import IPLANNER_SIM_CAMERA, PinholeCamera


def test_iplanner_12_value_file(tmp_path):
    p = tmp_path / "depth_intrinsic.txt"
    p.write_text("205.47 0 320.5 0 0 205.47 180.5 0 0 0 1 0\n")
    cam = PinholeCamera.from_iplanner_file(p)
    assert cam == IPLANNER_SIM_CAMERA
    assert (cam.width, cam.height) == (640, 360)
    np.testing.assert_allclose(
        cam.to_iplanner_values(), [205.47, 0, 320.5, 0, 0, 205.47, 180.5, 0, 0, 0, 1, 0]
    )


def test_iplanner_16_value_bracketed_file(tmp_path):
    p = tmp_path / "depth_intrinsic.txt"
    vals = [300.0, 0.0, 160.0, 0.0, 0.0, 310.0, 120.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    p.write_text(str(vals) + "\n")
    cam = PinholeCamera.from_iplanner_file(p, width=320, height=240)
    assert (cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height) == (300.0, 310.0, 160.0, 120.0, 320, 240)


def test_bad_intrinsic_file_names_file_and_line(tmp_path):
    p = tmp_path / "depth_intrinsic.txt"
    p.write_text("\n1 2 3 4 5\n")
    with pytest.raises(DataFormatError, match=r"depth_intrinsic.txt:2"):
        PinholeCamera.from_iplanner_file(p)
    p.write_text("205 0 x 0 0 205 180 0 0 0 1 0\n")
    with pytest.raises(DataFormatError, match="depth_intrinsic.txt:1"):
        PinholeCamera.from_iplanner_file(p)


def test_projection_backprojection_round_trip():
    cam = PinholeCamera(64, 48, 50.0, 52.0, 31.5, 23.5)
    rng = np.random.default_rng(0)
    u, v = rng.uniform(0, 63, 100), rng.uniform(0, 47, 100)
    d = rng.uniform(0.2, 10.0, 100)
    pts = cam.backproject_pixels(u, v, d)
    uv, z = cam.project(pts)
    np.testing.assert_allclose(uv, np.stack([u, v], 1), atol=1e-9)
    np.testing.assert_allclose(z, d, atol=1e-12)
    # Image-wise back-projection agrees with the pixel version and with K^-1.
    depth = rng.uniform(0.5, 5.0, (48, 64)).astype(np.float32)
    P = cam.backproject(depth)
    vv, uu = 7, 40
    np.testing.assert_allclose(P[vv, uu], depth[vv, uu] * cam.K_inv @ [uu, vv, 1.0], rtol=1e-5)
    uv2, _ = cam.project(P.reshape(-1, 3))
    np.testing.assert_allclose(uv2.reshape(48, 64, 2)[vv, uu], [uu, vv], atol=1e-3)
    np.testing.assert_allclose(cam.K @ cam.K_inv, np.eye(3), atol=1e-12)


def test_points_behind_camera_are_nan():
    uv, _ = IPLANNER_SIM_CAMERA.project([[0.0, 0.0, -1.0], [0.0, 0.0, 2.0]])
    assert np.isnan(uv[0]).all() and np.allclose(uv[1], [320.5, 180.5])


def test_resized_keeps_rays():
    cam = IPLANNER_SIM_CAMERA.resized(320, 180)
    assert (cam.width, cam.height) == (320, 180) and cam.fx == pytest.approx(205.47 / 2)
    # The centre of the image covers the same ray in both cameras.
    r_full = IPLANNER_SIM_CAMERA.K_inv @ [319.5, 179.5, 1.0]
    r_half = cam.K_inv @ [159.5, 89.5, 1.0]
    np.testing.assert_allclose(r_full, r_half, atol=1e-12)

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dearllava.errors import ConfigError
from dearllava.geometry import frames as F


def _random_pose7(rng):
    q = Rotation.random(random_state=rng.integers(1 << 30)).as_quat()
    return np.concatenate([rng.normal(size=3) * 5.0, q])


def test_pose7_matrix_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        p = _random_pose7(rng)
        T = F.pose7_to_matrix(p)
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
        back = F.matrix_to_pose7(T)
        q_ref = p[3:] if p[6] >= 0 else -p[3:]
        np.testing.assert_allclose(back[:3], p[:3], atol=1e-12)
        np.testing.assert_allclose(back[3:], q_ref, atol=1e-9)


def test_known_yaw_pose():
    # 90 deg yaw about z: base x axis points along world +y.
    T = F.pose7_to_matrix([1.0, 2.0, 0.0, 0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])
    np.testing.assert_allclose(F.transform_points(T, [1.0, 0.0, 0.0]), [1.0, 3.0, 0.0], atol=1e-12)
    x, y, yaw = F.matrix_to_se2(T)
    assert (x, y) == (1.0, 2.0) and yaw == pytest.approx(np.pi / 2)
    np.testing.assert_allclose(F.se2_to_matrix(1.0, 2.0, np.pi / 2), T, atol=1e-12)


def test_extrinsic7_order_and_inverse():
    T = F.camera_mount(0.5, 0.2, x_m=0.1)
    e = F.matrix_to_extrinsic7(T)
    np.testing.assert_allclose(e[4:], [0.1, 0.0, 0.5], atol=1e-12)  # translation last
    np.testing.assert_allclose(F.extrinsic7_to_matrix(e), T, atol=1e-12)
    np.testing.assert_allclose(F.invert_transform(T) @ T, np.eye(4), atol=1e-12)


def test_camera_mount_axes():
    # Untilted: optical z (forward) is base +x, optical x (right) is base -y, optical y (down) is base -z.
    R = F.camera_mount(1.0, 0.0)[:3, :3]
    np.testing.assert_allclose(R @ [0, 0, 1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, -1], atol=1e-12)
    # Tilt > 0 looks down: optical axis gets a negative z component.
    fwd = F.camera_mount(1.0, 0.3)[:3, :3] @ [0, 0, 1]
    np.testing.assert_allclose(fwd, [np.cos(0.3), 0.0, -np.sin(0.3)], atol=1e-12)


def test_torch_matches_numpy_and_has_gradients():
    rng = np.random.default_rng(1)
    poses = np.stack([_random_pose7(rng) for _ in range(4)])
    pts = rng.normal(size=(4, 6, 3))
    odom = torch.tensor(poses, requires_grad=True)
    T = F.pose7_to_matrix_torch(odom)
    out = F.transform_points_torch(T, torch.tensor(pts))
    for b in range(4):
        np.testing.assert_allclose(T[b].detach().numpy(), F.pose7_to_matrix(poses[b]), atol=1e-12)
        np.testing.assert_allclose(
            out[b].detach().numpy(), F.transform_points(F.pose7_to_matrix(poses[b]), pts[b]), atol=1e-12
        )
    out.sum().backward()
    assert torch.isfinite(odom.grad).all() and odom.grad[:, :3].abs().sum() > 0


def test_bad_input_raises():
    with pytest.raises(ConfigError):
        F.pose7_to_matrix([0, 0, 0, 0, 0, 0, 0])
    with pytest.raises(ConfigError):
        F.pose7_to_matrix([0, 0, 0, 1])

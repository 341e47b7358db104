import torch

from dearllava.geometry.spline import spline_trajectory, straight_reference


def test_spline_passes_through_origin_and_keypoints():
    torch.manual_seed(0)
    kp = torch.randn(3, 5, 3, dtype=torch.float64) * 3.0
    traj = spline_trajectory(kp, step=0.1)
    assert traj.shape == (3, 51, 3)
    assert torch.allclose(traj[:, 0], torch.zeros(3, 3, dtype=torch.float64))
    for k in range(5):
        assert torch.allclose(traj[:, 10 * (k + 1)], kp[:, k], atol=1e-12)


def test_spline_gradients_flow_to_keypoints():
    kp = torch.tensor(
        [[[1.0, 0.0, 0.0], [2.0, 0.5, 0.0], [3.0, 1.0, 0.0], [4.0, 1.0, 0.0], [5.0, 0.0, 0.0]]],
        requires_grad=True,
    )
    traj = spline_trajectory(kp)
    traj[:, 15, 1].backward()  # a point between keypoints 1 and 2 (1-based)
    g = kp.grad[0, :, 1]
    assert torch.isfinite(kp.grad).all()
    assert g[0] > 0.3 and g[1] > 0.3  # its two neighbouring knots dominate
    assert g[4].abs() < 1e-12  # local support: far keypoint has no influence
    assert kp.grad[0, :, 0].abs().max() < 1e-12  # y of the sample does not depend on x


def test_straight_line_keypoints_give_straight_evenly_spaced_path():
    goal = torch.tensor([[5.0, 2.5, 0.0]])
    kp = straight_reference(goal, 6)[:, 1:]  # 5 evenly spaced keypoints on the line
    traj = spline_trajectory(kp, step=0.1)
    ref = straight_reference(goal, traj.shape[1])
    assert torch.allclose(traj, ref, atol=1e-5)
    ds = (ref[:, 1:] - ref[:, :-1]).norm(dim=-1)
    assert torch.allclose(ds, torch.full_like(ds, goal.norm().item() / 50), atol=1e-6)


def test_non_multiple_step_still_ends_at_last_keypoint():
    kp = torch.randn(2, 3, 3)
    traj = spline_trajectory(kp, step=0.4)
    assert torch.allclose(traj[:, -1], kp[:, -1], atol=1e-6)

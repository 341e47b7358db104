"""Frames, rigid transforms, the pinhole camera and the keypoint spline (see docs/INTERFACES.md)."""

from dearllava.lazy import lazy_exports

# name -> submodule: imported on first use (the torch-based ones stay unimported for light users)
_EXPORTS = {
    "IPLANNER_SIM_CAMERA": "camera",
    "R_BASEALIGNED_FROM_OPTICAL": "frames",
    "PinholeCamera": "camera",
    "camera_mount": "frames",
    "extrinsic7_to_matrix": "frames",
    "invert_transform": "frames",
    "matrix_to_extrinsic7": "frames",
    "matrix_to_pose7": "frames",
    "matrix_to_se2": "frames",
    "pose7_to_matrix": "frames",
    "pose7_to_matrix_torch": "frames",
    "se2_to_matrix": "frames",
    "spline_trajectory": "spline",
    "straight_reference": "spline",
    "transform_points": "frames",
    "transform_points_torch": "frames",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__all__ = list(_EXPORTS)

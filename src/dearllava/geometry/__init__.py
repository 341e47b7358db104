"""Frames, rigid transforms, the pinhole camera and the keypoint spline (see docs/INTERFACES.md)."""

from dearllava.geometry.camera import IPLANNER_SIM_CAMERA, PinholeCamera
from dearllava.geometry.frames import (
    R_BASEALIGNED_FROM_OPTICAL,
    camera_mount,
    extrinsic7_to_matrix,
    invert_transform,
    matrix_to_extrinsic7,
    matrix_to_pose7,
    matrix_to_se2,
    pose7_to_matrix,
    pose7_to_matrix_torch,
    se2_to_matrix,
    transform_points,
    transform_points_torch,
)
from dearllava.geometry.spline import spline_trajectory, straight_reference

__all__ = [
    "IPLANNER_SIM_CAMERA",
    "R_BASEALIGNED_FROM_OPTICAL",
    "PinholeCamera",
    "camera_mount",
    "extrinsic7_to_matrix",
    "invert_transform",
    "matrix_to_extrinsic7",
    "matrix_to_pose7",
    "matrix_to_se2",
    "pose7_to_matrix",
    "pose7_to_matrix_torch",
    "se2_to_matrix",
    "spline_trajectory",
    "straight_reference",
    "transform_points",
    "transform_points_torch",
]

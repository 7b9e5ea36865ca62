"""Geometry: rotations (6D, SO(3), wxyz quaternions), SE(3) poses, pinhole camera and crop windows.

Batched torch on any leading dims; numpy in -> numpy out. Poses are 4x4 `T_a_b` (frame b in frame a), SI
units, OpenCV camera axes; see docs/architecture.md, "Conventions".
"""

from kinefuse.geometry.camera import (
    R_CV_FROM_MJCAM,
    K_from_fovy,
    T_world_cam_from_mujoco,
    backproject,
    crop_intrinsics,
    crop_transform,
    fovy_from_fy,
    mujoco_quat_wxyz_to_matrix,
    project,
)
from kinefuse.geometry.rotations import (
    geodesic_angle,
    make_generator,
    matrix_to_quat_wxyz,
    matrix_to_rot6d,
    quat_wxyz_to_matrix,
    random_rotation,
    rot6d_to_matrix,
    so3_exp,
    so3_log,
)
from kinefuse.geometry.se3 import (
    egocentric_delta,
    egocentric_update,
    is_valid_se3,
    make_T,
    perturb_pose,
    se3_compose,
    se3_inverse,
    transform_points,
)

__all__ = [
    "R_CV_FROM_MJCAM",
    "K_from_fovy",
    "T_world_cam_from_mujoco",
    "backproject",
    "crop_intrinsics",
    "crop_transform",
    "egocentric_delta",
    "egocentric_update",
    "fovy_from_fy",
    "geodesic_angle",
    "is_valid_se3",
    "make_T",
    "make_generator",
    "matrix_to_quat_wxyz",
    "matrix_to_rot6d",
    "mujoco_quat_wxyz_to_matrix",
    "perturb_pose",
    "project",
    "quat_wxyz_to_matrix",
    "random_rotation",
    "rot6d_to_matrix",
    "se3_compose",
    "se3_inverse",
    "so3_exp",
    "so3_log",
    "transform_points",
]

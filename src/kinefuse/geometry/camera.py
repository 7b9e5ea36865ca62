"""Pinhole camera: projection, back-projection, crop windows, and MuJoCo camera conversion.

Conventions (docs/architecture.md, "Conventions"):
- Camera axes are OpenCV: x right, y down, z forward. MuJoCo cameras look along -z with y up; this module is
  the ONE place that converts (`R_CV_FROM_MJCAM`, `T_world_cam_from_mujoco`).
- Pixel coordinates are OpenCV's: integer (u, v) is the CENTRE of pixel (column u, row v); an image W px wide
  spans u in [-0.5, W - 0.5]. This is the convention of cv2.projectPoints and cv2.warpAffine /
  cv2.warpPerspective, and with it a MuJoCo W x H render has its principal point at ((W-1)/2, (H-1)/2).

Torch functions take any leading dims (numpy in -> numpy out), float32/float64, and are differentiable.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from kinefuse.errors import InputError
from kinefuse.geometry._backend import array_io, check_tail
from kinefuse.geometry.rotations import quat_wxyz_to_matrix
from kinefuse.geometry.se3 import make_T

__all__ = [
    "R_CV_FROM_MJCAM",
    "project",
    "backproject",
    "crop_transform",
    "crop_intrinsics",
    "T_world_cam_from_mujoco",
    "mujoco_quat_wxyz_to_matrix",
    "fovy_from_fy",
    "K_from_fovy",
]

#: Rotation taking vectors in MuJoCo camera axes (x right, y up, looking along -z) to OpenCV camera axes
#: (x right, y down, z forward): p_cv = R_CV_FROM_MJCAM @ p_mjcam. It is its own inverse. Read-only.
R_CV_FROM_MJCAM = np.diag([1.0, -1.0, -1.0])
R_CV_FROM_MJCAM.setflags(write=False)

#: MuJoCo quaternions (`body_quat`, `xquat`, `cam_quat`, free-joint qpos[3:7]) are wxyz, as ours.
mujoco_quat_wxyz_to_matrix = quat_wxyz_to_matrix

_MIN_Z_M = 1e-9  # |z| below this is clamped in `project` so that the result stays finite (metres)


@array_io("K", "p_cam")
def project(K: torch.Tensor, p_cam: torch.Tensor) -> torch.Tensor:
    """Project camera-frame points to pixels (OpenCV pinhole, no distortion): uv = (K p)_{xy} / z.

    Points must be in front of the camera (z > 0) to be meaningful; |z| < 1e-9 m is clamped (sign kept) so
    the output stays finite. Callers mask points with z <= 0 themselves.

    Args:
        K: ...x3x3 intrinsics, px.
        p_cam: ...xNx3 points in the OpenCV camera frame, m (leading dims broadcast with K's).

    Returns:
        ...xNx2 pixel coordinates (u right, v down; integer = pixel centre).
    """
    check_tail(K, (3, 3), "K", "project")
    check_tail(p_cam, (3,), "p_cam", "project")
    if p_cam.dim() < 2:
        raise InputError(f"project: p_cam must have shape ...xNx3, got {tuple(p_cam.shape)}")
    h = p_cam @ K.transpose(-1, -2)
    z = h[..., 2:]
    z = torch.where(z >= 0, z.clamp_min(_MIN_Z_M), z.clamp_max(-_MIN_Z_M))
    return h[..., :2] / z


@array_io("K", "depth_m")
def backproject(K: torch.Tensor, depth_m: torch.Tensor) -> torch.Tensor:
    """Back-project a depth image to camera-frame points (OpenCV axes); pixel (u, v) centres are integers.

    Depth is the z coordinate (not the ray length), as MuJoCo's and most RGB-D depth images. Invalid depth
    (0, negative or non-finite) gives the zero point.

    Args:
        K: ...x3x3 intrinsics, px (leading dims broadcast with depth_m's).
        depth_m: ...xHxW depth, m.

    Returns:
        ...xHxWx3 points, m.
    """
    check_tail(K, (3, 3), "K", "backproject")
    if depth_m.dim() < 2:
        raise InputError(f"backproject: depth_m must have shape ...xHxW, got {tuple(depth_m.shape)}")
    H, W = depth_m.shape[-2:]
    valid = torch.isfinite(depth_m) & (depth_m > 0)
    z = torch.where(valid, depth_m, torch.zeros_like(depth_m))
    u = torch.arange(W, dtype=depth_m.dtype, device=depth_m.device)
    v = torch.arange(H, dtype=depth_m.dtype, device=depth_m.device)[:, None]
    fx, s, cx = (K[..., 0, i][..., None, None] for i in range(3))
    fy, cy = K[..., 1, 1][..., None, None], K[..., 1, 2][..., None, None]
    y_n = (v - cy) / fy
    x_n = (u - cx - s * y_n) / fx
    x_n, y_n = torch.broadcast_tensors(x_n, y_n)
    return torch.stack(torch.broadcast_tensors(x_n * z, y_n * z, z), dim=-1)


@array_io("center_uv", "radius_px")
def crop_transform(center_uv: torch.Tensor, radius_px: torch.Tensor, out_px: int) -> torch.Tensor:
    """Pixel map S from an image to a square crop window (FoundationPose-style crop, exact pixel centres).

    The window is the square [c - r, c + r]^2 in continuous pixel coordinates (its outer edges), resampled to
    out_px x out_px; crop pixel j's centre sits at source u = c_u - r + (j + 0.5) * 2r / out_px. Hence, with
    a = out_px / (2 r): u_crop = a (u - c_u + r) - 0.5, and the window centre c maps to ((out_px-1)/2,)*2.
    `cv2.warpAffine(img, S[:2], (out_px, out_px))` (or warpPerspective with S) produces exactly this crop.

    Args:
        center_uv: ...x2 window centre, px.
        radius_px: ... (or scalar) half side of the window, px, > 0.
        out_px: side of the output crop, px.

    Returns:
        ...x3x3 S with uv1_crop = S @ uv1_image.
    """
    check_tail(center_uv, (2,), "center_uv", "crop_transform")
    if isinstance(out_px, bool) or not isinstance(out_px, int | np.integer) or out_px <= 0:
        raise InputError(f"crop_transform: out_px must be a positive int, got {out_px!r}")
    if not bool((radius_px > 0).all()) or not bool(torch.isfinite(radius_px).all()):
        raise InputError("crop_transform: radius_px must be finite and > 0")
    cu, cv = center_uv[..., 0], center_uv[..., 1]
    cu, cv, r = torch.broadcast_tensors(cu, cv, radius_px)
    a = out_px / (2.0 * r)
    zero, one = torch.zeros_like(a), torch.ones_like(a)
    rows = (
        torch.stack((a, zero, a * (r - cu) - 0.5), dim=-1),
        torch.stack((zero, a, a * (r - cv) - 0.5), dim=-1),
        torch.stack((zero, zero, one), dim=-1),
    )
    return torch.stack(rows, dim=-2)


@array_io("K", "center_uv", "radius_px")
def crop_intrinsics(
    K: torch.Tensor, center_uv: torch.Tensor, radius_px: torch.Tensor, out_px: int
) -> torch.Tensor:
    """Intrinsics of a square crop window: K_crop = S @ K, S = `crop_transform(center_uv, radius_px, out_px)`.

    Projecting with K_crop gives the pixel in the crop that cv2.warpAffine(img, S[:2], (out_px, out_px))
    produces; the window centre maps to ((out_px-1)/2, (out_px-1)/2).

    Args:
        K: ...x3x3 intrinsics of the full image, px.
        center_uv: ...x2 window centre in the full image, px.
        radius_px: ... (or scalar) half side of the window, px.
        out_px: side of the crop, px.

    Returns:
        ...x3x3 crop intrinsics.
    """
    check_tail(K, (3, 3), "K", "crop_intrinsics")
    return crop_transform(center_uv, radius_px, out_px) @ K


@array_io("cam_xpos", "cam_xmat")
def T_world_cam_from_mujoco(cam_xpos: torch.Tensor, cam_xmat: torch.Tensor) -> torch.Tensor:
    """OpenCV camera frame in the world, `T_world_cam`, from MuJoCo's `data.cam_xpos` and `data.cam_xmat`.

    MuJoCo's cam_xmat is row-major and its columns are the MuJoCo camera axes in world coordinates (x right,
    y up, looking along -z). The OpenCV camera (x right, y down, z forward) is
    R_world_cam = R_world_mjcam @ R_CV_FROM_MJCAM^T, at the same position.

    Args:
        cam_xpos: ...x3 camera position in the world, m.
        cam_xmat: ...x9 (MuJoCo's flat row-major layout) or ...x3x3 camera orientation.

    Returns:
        ...x4x4 `T_world_cam` with OpenCV camera axes.
    """
    check_tail(cam_xpos, (3,), "cam_xpos", "T_world_cam_from_mujoco")
    if cam_xmat.dim() >= 1 and cam_xmat.shape[-1] == 9:
        cam_xmat = cam_xmat.reshape(*cam_xmat.shape[:-1], 3, 3)
    check_tail(cam_xmat, (3, 3), "cam_xmat", "T_world_cam_from_mujoco")
    flip = torch.tensor(np.array(R_CV_FROM_MJCAM), dtype=cam_xmat.dtype, device=cam_xmat.device)
    return make_T(cam_xmat @ flip.T, cam_xpos)


def fovy_from_fy(fy: float | np.ndarray, height: int) -> float | np.ndarray:
    """MuJoCo's vertical field of view from a focal length: fovy = 2 atan(H / (2 fy)), degrees.

    Args:
        fy: vertical focal length, px.
        height: image height H, px.

    Returns:
        fovy, degrees (MuJoCo's `cam_fovy` / MJCF `fovy`).
    """
    fy_arr = np.asarray(fy, dtype=np.float64)
    if height <= 0 or not np.all(np.isfinite(fy_arr)) or np.any(fy_arr <= 0):
        raise InputError(f"fovy_from_fy: need fy > 0 and height > 0, got fy={fy!r}, height={height!r}")
    out = np.degrees(2.0 * np.arctan(height / (2.0 * fy_arr)))
    return float(out) if out.ndim == 0 else out


def K_from_fovy(fovy_deg: float, width: int, height: int) -> np.ndarray:
    """Intrinsics of a MuJoCo camera rendered at width x height: MuJoCo's fovy is vertical, pixels square.

    fy = fx = H / (2 tan(fovy/2)); principal point ((W-1)/2, (H-1)/2) in the integer-pixel-centre convention
    (the optical axis hits the middle of the image).

    Args:
        fovy_deg: vertical field of view, degrees, in (0, 180).
        width: image width W, px.
        height: image height H, px.

    Returns:
        3x3 float64 numpy array.
    """
    if not (0.0 < float(fovy_deg) < 180.0) or width <= 0 or height <= 0:
        raise InputError(
            f"K_from_fovy: need 0 < fovy_deg < 180 and positive size, got {fovy_deg!r}, {width!r}x{height!r}"
        )
    f = height / (2.0 * math.tan(math.radians(float(fovy_deg)) / 2.0))
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])

"""AprilTag ground truth: a tag on a plate rigidly attached to the tool gives a reference pose where visible.

The paper scores its real-world runs against an AprilTag on the tool. Here the tag is detected with OpenCV's
ArUco module and its AprilTag 36h11 dictionary (AprilTag corner refinement; `opencv-python-headless`, already
a dependency, so no further binding is needed), and its pose solved with IPPE for squares. With T_obj_tag the
plate's known mounting (the tag's pose in the tool frame), each frame where the tag is found gives the
reference tool pose T_cam_obj = T_cam_tag @ inv(T_obj_tag).

Tag frame (OpenCV ArUco's): origin at the tag's centre, x to the right and y up as the tag is read, z out of
its printed face. `size_m` is the side of the black square (AprilTag's convention); the plate adds a one-cell
white margin around it.

For simulated episodes, `render_tag_plate` draws such a plate into the frames (colour and depth, occluded by
whatever the depth map shows in front of it): a textured square in the plate's pose, composited by ray
casting, so that the detector is tested on images of the tool's true pose. `kinefuse data export
--tag-plate` uses it (`export_episode_with_plate`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from kinefuse.errors import InputError

FAMILIES = {"tag36h11": cv2.aruco.DICT_APRILTAG_36h11, "tag25h9": cv2.aruco.DICT_APRILTAG_25h9}
CELLS = {"tag36h11": 8, "tag25h9": 7}  # cells across the black square (data bits + the black border)
PLATE_GAP_M = 0.005  # (m) gap between the tool's back end and the plate's edge of the automatic plate


@dataclass(frozen=True)
class TagPlate:
    """An AprilTag on a plate rigidly attached to the tool.

    Attributes:
        family: "tag36h11" (default) or "tag25h9".
        tag_id: the tag's id in its family.
        size_m: side of the tag's black square, m.
        T_obj_tag: (4, 4) the tag's pose in the tool frame, m.
    """

    family: str
    tag_id: int
    size_m: float
    T_obj_tag: np.ndarray

    @property
    def plate_m(self) -> float:
        """Side of the plate (the black square plus a one-cell white margin each side), m."""
        c = CELLS[self.family]
        return self.size_m * (c + 2) / c

    def to_dict(self) -> dict:
        return {
            "family": self.family,
            "id": self.tag_id,
            "size_m": self.size_m,
            "T_obj_tag": np.asarray(self.T_obj_tag).round(9).tolist(),
        }


def load_plate(path: str | os.PathLike, flag: str = "--tag") -> TagPlate:
    """A TagPlate from JSON: {"family": "tag36h11", "id": 0, "size_m": 0.04, "T_obj_tag": 4x4 list}."""
    from kinefuse.track.inputs import check_pose

    path = Path(path)
    where = f"{flag} {path}"
    if not path.is_file():
        raise InputError(f"{where}: file does not exist")
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{where}: not valid JSON ({exc})") from None
    if not isinstance(d, dict):
        raise InputError(f"{where}: expected a JSON object")
    family = d.get("family", "tag36h11")
    if family not in FAMILIES:
        raise InputError(f"{where}: family {family!r} not supported ({', '.join(FAMILIES)})")
    tag_id, size = d.get("id", 0), d.get("size_m")
    if not isinstance(tag_id, int) or isinstance(tag_id, bool) or tag_id < 0:
        raise InputError(f"{where}: id must be an integer >= 0")
    if not isinstance(size, int | float) or isinstance(size, bool) or not 0 < size < 1:
        raise InputError(f"{where}: size_m must be the tag's black-square side in metres (0 < size_m < 1)")
    try:
        T = check_pose("T_obj_tag", np.asarray(d.get("T_obj_tag"), dtype=np.float64))
    except (ValueError, TypeError) as exc:
        raise InputError(f"{where}: T_obj_tag: {exc}") from None
    return TagPlate(family, tag_id, float(size), T)


def save_plate(plate: TagPlate, path: str | os.PathLike) -> Path:
    from kinefuse.fileio import atomic_write_json

    atomic_write_json(path, plate.to_dict())
    return Path(path)


def plate_behind_tool(tool, T_cam_obj0: np.ndarray, size_m: float = 0.04, tag_id: int = 0) -> TagPlate:
    """A plate beyond the tool's back end (-z), its face turned to the camera at the first frame.

    The tag's y axis runs along the tool's long axis, its face normal (z) is the direction to the camera at
    frame 0 with the long-axis part removed; the plate's near edge is PLATE_GAP_M past the tool's back end.
    """
    plate = TagPlate("tag36h11", tag_id, size_m, np.eye(4))
    R0, t0 = T_cam_obj0[:3, :3], T_cam_obj0[:3, 3]
    to_cam = R0.T @ (-t0 / np.linalg.norm(t0))  # object frame
    y = -np.asarray(tool.axis, dtype=np.float64)  # tag "up" points away from the tool
    z = to_cam - (to_cam @ y) * y
    if np.linalg.norm(z) < 1e-6:
        z = np.cross(y, [1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.cross(y, [0.0, 1.0, 0.0])
    z = z / np.linalg.norm(z)
    x = np.cross(y, z)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    back = float(np.min(tool.mesh.vertices @ tool.axis))  # the back end along the axis (negative)
    T[:3, 3] = (back - PLATE_GAP_M - plate.plate_m / 2) * np.asarray(tool.axis)
    return TagPlate(plate.family, tag_id, size_m, T)


def tag_texture(plate: TagPlate, px_per_cell: int = 16) -> np.ndarray:
    """The plate's image (uint8 grey): the tag's black square with a one-cell white margin."""
    c = CELLS[plate.family]
    d = cv2.aruco.getPredefinedDictionary(FAMILIES[plate.family])
    tag = cv2.aruco.generateImageMarker(d, plate.tag_id, c * px_per_cell, borderBits=1)
    m = px_per_cell
    return cv2.copyMakeBorder(tag, m, m, m, m, cv2.BORDER_CONSTANT, value=255)


def render_tag_plate(
    rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, T_cam_obj: np.ndarray, plate: TagPlate, texture=None
) -> tuple[np.ndarray, np.ndarray]:
    """Draw the plate into one frame: (rgb, depth) copies with the plate where it is in front of the scene.

    Ray casting per pixel: the plate's plane is intersected with each pixel's ray; inside the plate and nearer
    than the depth map (or where depth is 0), the pixel takes the texture (front face, bilinear) or a grey
    back face, and the plate's depth.
    """
    tex = tag_texture(plate) if texture is None else texture
    H, W = depth.shape
    T = T_cam_obj @ plate.T_obj_tag
    R, c = T[:3, :3], T[:3, 3]
    n = R[:, 2]
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    dx = (u - K[0, 2] - K[0, 1] * (v - K[1, 2]) / K[1, 1]) / K[0, 0]
    dy = (v - K[1, 2]) / K[1, 1]  # ray (dx, dy, 1): depth along the optical axis is t
    denom = n[0] * dx + n[1] * dy + n[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (n @ c) / denom
    px = t * dx - c[0], t * dy - c[1], t - c[2]
    a = R[0, 0] * px[0] + R[1, 0] * px[1] + R[2, 0] * px[2]  # tag-frame x
    b = R[0, 1] * px[0] + R[1, 1] * px[1] + R[2, 1] * px[2]  # tag-frame y
    half = plate.plate_m / 2
    inside = np.isfinite(t) & (t > 1e-3) & (np.abs(a) <= half) & (np.abs(b) <= half)
    inside &= (depth <= 0) | (t < depth)
    if not inside.any():
        return rgb, depth
    S = tex.shape[0]
    mx = ((a / plate.plate_m + 0.5) * S - 0.5).astype(np.float32)
    my = ((0.5 - b / plate.plate_m) * S - 0.5).astype(np.float32)
    grey = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float32)
    grey = 20.0 + grey * (215.0 / 255.0)  # printed black/white under the scene light
    front = denom < 0  # the printed face looks at the camera
    shade = np.where(front, grey, 128.0)
    out_rgb = rgb.copy()
    out_rgb[inside] = np.round(shade[inside])[:, None].astype(np.uint8)
    out_depth = depth.copy()
    out_depth[inside] = t[inside].astype(np.float32)
    return out_rgb, out_depth


def render_episode_plate(arrays: dict, plate: TagPlate) -> dict:
    """A copy of episode arrays with the plate drawn into every frame's rgb and depth (ground truth poses)."""
    tex = tag_texture(plate)
    rgb, depth = arrays["rgb"].copy(), arrays["depth"].copy()
    for t in range(len(rgb)):
        rgb[t], depth[t] = render_tag_plate(rgb[t], depth[t], arrays["K"], arrays["T_cam_obj"][t], plate, tex)
    return {**arrays, "rgb": rgb, "depth": depth}


def export_episode_with_plate(
    root: str | os.PathLike,
    episode: str | int | None,
    out: str | os.PathLike,
    fmt: str = "mcap",
    depth_encoding: str = "32FC1",
    tag_plate: str | os.PathLike = "auto",
) -> Path:
    """`kinefuse data export --tag-plate`: `kinefuse.data.ros.export_episode` with an AprilTag plate drawn in.

    `tag_plate`: "auto" (a 40 mm tag36h11 plate beyond the tool's back end, facing the camera at frame 0) or
    a plate file: the plate is drawn into every frame at the true pose and its description written beside the
    output (FILE.tag.json, or tag.json in a rosbag2 folder), ready for `kinefuse track --tag`.
    """
    from kinefuse import schema as S
    from kinefuse.data.io import episode_hand, episode_tool, read_episode
    from kinefuse.data.ros import write_recording
    from kinefuse.data.show import resolve_episode

    path = resolve_episode(root, episode)
    arrays, attrs = read_episode(path)
    if str(tag_plate) == "auto":
        tool = episode_tool(attrs)
        plate = plate_behind_tool(tool, arrays[S.T_CAM_OBJ][0])
    else:
        plate = load_plate(tag_plate, "--tag-plate")
    arrays = render_episode_plate(arrays, plate)
    hand = episode_hand(path, attrs, check_urdf=False)  # the joint names of its haptics
    out = write_recording(arrays, out, fmt=fmt, depth_encoding=depth_encoding, hand=hand)
    save_plate(plate, out / "tag.json" if fmt == "rosbag2" else out.with_suffix(".tag.json"))
    return out


class TagDetector:
    """Find the plate's tag in colour frames and solve the tool's reference pose."""

    def __init__(self, plate: TagPlate, K: np.ndarray) -> None:
        self.plate, self.K = plate, np.asarray(K, dtype=np.float64)
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
        d = cv2.aruco.getPredefinedDictionary(FAMILIES[plate.family])
        self.detector = cv2.aruco.ArucoDetector(d, params)
        s = plate.size_m / 2
        # IPPE_SQUARE's corner order: top-left, top-right, bottom-right, bottom-left (x right, y up)
        self.object_points = np.array([[-s, s, 0], [s, s, 0], [s, -s, 0], [-s, -s, 0]], dtype=np.float64)
        self.T_tag_obj = np.linalg.inv(plate.T_obj_tag)

    def T_cam_tag(self, rgb: np.ndarray) -> np.ndarray | None:
        """The tag's pose in the camera frame, or None where it is not found."""
        gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
        corners, ids, _ = self.detector.detectMarkers(gray)
        if ids is None:
            return None
        hit = [i for i, k in enumerate(ids.reshape(-1)) if k == self.plate.tag_id]
        if len(hit) != 1:
            return None
        img = corners[hit[0]].reshape(4, 2).astype(np.float64)
        ok, rvec, tvec = cv2.solvePnP(self.object_points, img, self.K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if not ok:
            return None
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec.reshape(3)
        return T

    def reference(self, rgb: np.ndarray) -> np.ndarray | None:
        """The tool's reference pose T_cam_obj from the tag, or None where the tag is not found."""
        T = self.T_cam_tag(rgb)
        return None if T is None else T @ self.T_tag_obj


def tag_references(frames: list[dict], plate: TagPlate) -> tuple[np.ndarray, np.ndarray]:
    """(T, 4, 4) reference poses (NaN where unseen) and the (T,) mask of the frames where the tag is found."""
    det = TagDetector(plate, frames[0]["K"])
    refs = [det.reference(f["rgb"]) for f in frames]
    seen = np.array([r is not None for r in refs])
    out = np.full((len(frames), 4, 4), np.nan)
    for t, r in enumerate(refs):
        if r is not None:
            out[t] = r
    return out, seen


def tag_report(results: dict, frames: list[dict], plate: TagPlate, tool) -> dict:
    """Errors of every model against the tag reference (frames where it is seen) and, with ground truth,
    of the tag reference itself against the truth; with a text table under "table"."""
    from kinefuse.geometry.metrics import angular_error_deg, position_error_cm

    refs, seen = tag_references(frames, plate)
    n = int(seen.sum())

    def err(T):
        if n == 0:
            return {"pos_cm_mean": None, "ang_deg_mean": None}
        pos = position_error_cm(T[seen], refs[seen])
        ang = angular_error_deg(T[seen], refs[seen], tool.symmetry, tool.axis)
        return {
            "pos_cm_mean": float(np.mean(pos)),
            "pos_cm_median": float(np.median(pos)),
            "ang_deg_mean": float(np.mean(ang)),
            "ang_deg_median": float(np.median(ang)),
        }

    rows = {name: err(r["T"]) for name, r in results.items()}
    out = {
        "plate": plate.to_dict(),
        "frames_seen": n,
        "frames": len(frames),
        "seen_frames": [int(t) for t in np.nonzero(seen)[0]],
        "models": rows,
    }
    if all(f.get("T_cam_obj") is not None for f in frames):
        out["tag_vs_truth"] = err(np.stack([f["T_cam_obj"] for f in frames]))
        rows = {**rows, "tag vs truth": out["tag_vs_truth"]}
    lines = [
        f"AprilTag reference ({plate.family} id {plate.tag_id}, {plate.size_m * 1000:.0f} mm): "
        f"seen in {n}/{len(frames)} frames",
        f"{'':<14} {'pos err vs tag (cm)':>19} {'ang err vs tag (deg)':>20}",
    ]
    for name, e in rows.items():
        if e["pos_cm_mean"] is None:
            lines.append(f"{name:<14} {'n/a':>19} {'n/a':>20}")
        else:
            lines.append(f"{name:<14} {e['pos_cm_mean']:>19.2f} {e['ang_deg_mean']:>20.1f}")
    out["table"] = "\n".join(lines)
    return out

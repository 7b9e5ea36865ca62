"""From ROS messages to arrays: images (colour, depth), poses and transforms, header stamps."""

from __future__ import annotations

import numpy as np

from kinefuse.data.ros.topics import NS
from kinefuse.errors import InputError

COLOUR_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8")
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")  # 16-bit: millimetres; 32FC1: metres


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * NS + int(header.stamp.nanosec)


def _rigid(t, q) -> np.ndarray:
    """4x4 from a ROS translation (x, y, z fields) and quaternion (x, y, z, w fields)."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(np.array([q.x, q.y, q.z, q.w], dtype=np.float64)).as_matrix()
    T[:3, 3] = [t.x, t.y, t.z]
    return T


def _pose_matrix(p) -> np.ndarray:
    """geometry_msgs/Pose as 4x4."""
    return _rigid(p.position, p.orientation)


def _transform_matrix(tr) -> np.ndarray:
    """geometry_msgs/Transform as 4x4."""
    return _rigid(tr.translation, tr.rotation)


def decode_colour(msg, topic: str) -> np.ndarray:
    """An HxWx3 uint8 RGB image of a sensor_msgs/Image in one of `COLOUR_ENCODINGS`."""
    enc = msg.encoding
    if enc not in COLOUR_ENCODINGS:
        raise InputError(
            f"topic {topic}: colour encoding {enc!r} not supported ({', '.join(COLOUR_ENCODINGS)})"
        )
    ch = 4 if enc.endswith("a8") else 3
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if step < w * ch or data.size < h * step:
        raise InputError(f"topic {topic}: {data.size} bytes for a {w}x{h} {enc} image with step {step}")
    img = data[: h * step].reshape(h, step)[:, : w * ch].reshape(h, w, ch)[..., :3]
    return np.ascontiguousarray(img[..., ::-1] if enc.startswith("bgr") else img)


def decode_depth(msg, topic: str) -> np.ndarray:
    """An HxW float32 depth map, metres (0 = invalid), of a 16UC1/mono16 (mm) or 32FC1 (m) Image."""
    enc = msg.encoding
    if enc not in DEPTH_ENCODINGS:
        raise InputError(
            f"topic {topic}: depth encoding {enc!r} not supported (16UC1 or mono16 in mm, 32FC1 in m)"
        )
    size = 4 if enc == "32FC1" else 2
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if step < w * size or data.size < h * step:
        raise InputError(f"topic {topic}: {data.size} bytes for a {w}x{h} {enc} image with step {step}")
    rows = data[: h * step].reshape(h, step)[:, : w * size]
    dt = np.dtype(np.float32 if size == 4 else np.uint16).newbyteorder(">" if msg.is_bigendian else "<")
    a = np.ascontiguousarray(rows).view(dt).reshape(h, w)
    if size == 4:
        d = a.astype(np.float32)
        d[~np.isfinite(d)] = 0.0
        if np.any(d < 0):
            raise InputError(f"topic {topic}: negative depth values")
        return d
    return (a.astype(np.float32) / 1000.0).astype(np.float32)

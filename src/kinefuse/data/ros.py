"""ROS 2 recordings in and out: read an MCAP file or a rosbag2 folder into episode arrays, export an episode.

A recording holds the wrist camera's colour image and aligned depth (sensor_msgs/Image), its CameraInfo, the
hand's JointState, one geometry_msgs/WrenchStamped per F/T sensor, a contact topic (a JointState whose `name`
lists the joints carrying a contact sensor and whose `position` is 0/1), and optionally a ground-truth tool
pose (geometry_msgs/PoseStamped in the camera frame) and /tf_static (for the palm pose). Which topic is which
is a `TopicMap`, read from a YAML or JSON file (`load_topic_map`); every key has a default (`DEFAULT_TOPICS`).

Time alignment (`read_recording`): the colour frames define the camera clock (header stamps). Depth is the
message nearest in time, at most `max_image_skew_s` away. Each haptic stream contributes its latest message
stamped at or before the frame and at most `max_age_s` old, as a tracker running live would see it; the tau
history of `kinefuse.data.haptics` is then built at the camera rate from these per-frame samples. A
joint-state or contact gap is an error; a missing, stale or non-finite wrench marks that sensor
`ft_available = 0` for the frame (the paper's sensor-failure case). Missing topics, wrong message types or
encodings, unsynchronised streams and header stamps that go backwards raise `InputError` naming the topic.

Reading and writing use the pure-Python `rosbags` package; no ROS installation is needed.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from kinefuse import schema as S
from kinefuse.errors import InputError

# ---- topic map ---------------------------------------------------------------------------------------------
IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH = "geometry_msgs/msg/WrenchStamped"
POSE = "geometry_msgs/msg/PoseStamped"
TF = "tf2_msgs/msg/TFMessage"

COLOUR_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8")
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")  # 16-bit: millimetres; 32FC1: metres
NS = 1_000_000_000
EXPORT_START_NS = 1_700_000_000 * NS  # header stamp of frame 0 in exported recordings (a fixed epoch time)
CAMERA_FRAME = "camera_color_optical_frame"  # frame_id written by the exporter (RealSense's name)


@dataclass(frozen=True)
class TopicMap:
    """Where each stream is in a recording, and the alignment tolerances.

    Attributes:
        color: sensor_msgs/Image, rgb8/bgr8/rgba8/bgra8.
        depth: sensor_msgs/Image aligned to colour, 16UC1/mono16 (mm) or 32FC1 (m); 0 or NaN = invalid.
        camera_info: sensor_msgs/CameraInfo of the colour camera (K from the first message).
        joint_states: sensor_msgs/JointState with every hand joint by name (velocity may be empty: then it is
            the finite difference of the aligned positions).
        contact: sensor_msgs/JointState, `name` = joints whose child link carries a contact sensor, `position`
            0/1; None = the hand has no contact sensors (contact is 0).
        wrench: geometry_msgs/WrenchStamped per F/T joint, force in the joint's child-link frame: a pattern
            with "{joint}" (default: one topic per F/T joint of the hand) or a {joint name: topic} dict.
        ground_truth: geometry_msgs/PoseStamped of the tool in the camera frame; optional (absent: no errors,
            only the proxy metrics).
        initial_pose: PoseStamped whose first message starts the track; None = the first ground-truth pose.
        tf_static: tf2_msgs/TFMessage; the palm pose in the camera frame is its chain camera -> palm_frame
            (only used to draw the hand; identity when absent).
        camera_frame: frame id of the camera; None = the CameraInfo's header.frame_id.
        palm_frame: frame id of the palm; None = the hand's palm link.
        max_image_skew_s: largest |depth stamp - colour stamp|.
        max_age_s: largest age of a haptic or pose sample at a camera frame.
    """

    color: str = "/camera/color/image_raw"
    depth: str = "/camera/aligned_depth_to_color/image_raw"
    camera_info: str = "/camera/color/camera_info"
    joint_states: str = "/joint_states"
    contact: str | None = "/hand/contact"
    wrench: str | dict[str, str] = "/hand/ft/{joint}"
    ground_truth: str | None = "/tool/pose_gt"
    initial_pose: str | None = None
    tf_static: str | None = "/tf_static"
    camera_frame: str | None = None
    palm_frame: str | None = None
    max_image_skew_s: float = 0.005
    max_age_s: float = 0.1
    extra: dict = field(default_factory=dict, repr=False, compare=False)

    def wrench_topics(self, ft_joints: list[str]) -> dict[str, str]:
        """{joint name: topic} of the F/T sensors."""
        if isinstance(self.wrench, dict):
            return dict(self.wrench)
        return {j: self.wrench.format(joint=j) for j in ft_joints}


DEFAULT_TOPICS = TopicMap()
_STR_OR_NONE = ("contact", "ground_truth", "initial_pose", "tf_static", "camera_frame", "palm_frame")


def _parse_problem(exc: Exception) -> str:
    """A parser's error in one line: a YAML error's problem and where it is ("line 2, column 3: expected
    <block end>, but found ..."), else the message with its line breaks folded."""
    problem, mark = getattr(exc, "problem", None), getattr(exc, "problem_mark", None)
    if problem and mark is not None:
        return f"line {mark.line + 1}, column {mark.column + 1}: {' '.join(str(problem).split())}"
    return " ".join(str(exc).split()) or type(exc).__name__


def load_topic_map(path: str | os.PathLike | None) -> TopicMap:
    """The topic map of a YAML or JSON file (keys of `TopicMap`; any key left out keeps its default).

    Raises:
        InputError: the file is missing or unreadable, or has an unknown key or a value of the wrong type.
    """
    if path is None:
        return DEFAULT_TOPICS
    path = Path(path)
    where = f"--topics {path}"
    if not path.is_file():
        raise InputError(f"{where}: file does not exist")
    try:
        text = path.read_text(encoding="utf-8")
        if path.suffix == ".json":
            data = json.loads(text)
        else:
            from ruamel.yaml import YAML

            data = YAML(typ="safe", pure=True).load(text)
    except Exception as exc:  # noqa: BLE001 - any parse failure is the user's file
        raise InputError(
            f"{where}: not valid {'JSON' if path.suffix == '.json' else 'YAML'} ({_parse_problem(exc)})"
        ) from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise InputError(f"{where}: expected a mapping of keys to topics, got {type(data).__name__}")
    known = {f.name for f in fields(TopicMap)} - {"extra"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise InputError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(sorted(known))})")
    for key, value in data.items():
        if key in ("max_image_skew_s", "max_age_s"):
            if not isinstance(value, int | float) or isinstance(value, bool) or not value > 0:
                raise InputError(f"{where}: {key} must be a number > 0, got {value!r}")
        elif key == "wrench":
            ok = isinstance(value, str) or (
                isinstance(value, dict)
                and all(isinstance(k, str) and isinstance(v, str) for k, v in value.items())
            )
            if not ok:
                raise InputError(
                    f"{where}: wrench must be a topic pattern with {{joint}} or a joint -> topic map"
                )
        elif not (isinstance(value, str) or (value is None and key in _STR_OR_NONE)):
            raise InputError(
                f"{where}: {key} must be a topic name{' or null' if key in _STR_OR_NONE else ''}"
            )
    return replace(DEFAULT_TOPICS, **data)


# ---- small helpers -----------------------------------------------------------------------------------------
def is_recording(path: str | os.PathLike) -> bool:
    """True for an MCAP file or a rosbag2 folder (a folder with metadata.yaml or an .mcap/.db3 file)."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file() or any(p.glob("*.mcap")) or any(p.glob("*.db3"))
    return p.suffix in (".mcap", ".db3")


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


# ---- reading -----------------------------------------------------------------------------------------------
@dataclass
class _Stream:
    topic: str
    stamps: list[int] = field(default_factory=list)
    values: list[Any] = field(default_factory=list)

    def add(self, stamp: int, value: Any) -> None:
        if self.stamps and stamp <= self.stamps[-1]:
            raise InputError(
                f"topic {self.topic}: header stamp of message {len(self.stamps)} "
                f"({stamp / NS:.6f} s) is not after the previous one ({self.stamps[-1] / NS:.6f} s); "
                "stamps must increase"
            )
        self.stamps.append(stamp)
        self.values.append(value)

    def array(self) -> np.ndarray:
        return np.asarray(self.stamps, dtype=np.int64)


def _latest(stream: _Stream, frames_ns: np.ndarray, max_age_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the index of the latest message at or before it and whether it is at most max_age old."""
    st = stream.array()
    idx = np.searchsorted(st, frames_ns, side="right") - 1
    ok = idx >= 0
    ok[ok] = frames_ns[ok] - st[idx[ok]] <= max_age_ns
    return np.maximum(idx, 0), ok


def _nearest(stream: _Stream, frames_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the index of the nearest message and |its stamp - the frame's| (ns)."""
    st = stream.array()
    hi = np.clip(np.searchsorted(st, frames_ns), 0, len(st) - 1)
    lo = np.clip(hi - 1, 0, len(st) - 1)
    pick = np.where(np.abs(st[lo] - frames_ns) <= np.abs(st[hi] - frames_ns), lo, hi)
    return pick, np.abs(st[pick] - frames_ns)


def _unsynced(topic: str, what: str, t: int, frames_ns: np.ndarray, limit_s: float) -> InputError:
    rel = (frames_ns[t] - frames_ns[0]) / NS
    return InputError(
        f"topic {topic}: no {what} within {limit_s * 1e3:.0f} ms of camera frame {t} (t = {rel:.3f} s); "
        "the streams are not synchronised (check the clocks, or raise the tolerance in the topic map)"
    )


def _tf_chain(transforms: dict[str, tuple[str, np.ndarray]], parent: str, child: str) -> np.ndarray | None:
    """T_parent_child from a static tf tree {child: (parent, T_parent_child)}; None when not connected."""

    def to_root(frame: str) -> list[tuple[str, np.ndarray]]:
        chain, seen = [(frame, np.eye(4))], {frame}
        T = np.eye(4)
        while frame in transforms and transforms[frame][0] not in seen:
            p, T_pf = transforms[frame]
            T = T_pf @ T  # T_p_start
            frame = p
            seen.add(frame)
            chain.append((frame, T.copy()))
        return chain  # (ancestor, T_ancestor_start)

    a = dict(to_root(parent))
    for anc, T_anc_child in to_root(child):
        if anc in a:
            return np.linalg.inv(a[anc]) @ T_anc_child
    return None


def read_recording(
    path: str | os.PathLike, topics: TopicMap | None = None, hand=None
) -> tuple[dict[str, np.ndarray], dict]:
    """Read a ROS 2 recording (MCAP file or rosbag2 folder) and align it to the camera frames.

    Args:
        path: an .mcap file, or a rosbag2 folder (MCAP or sqlite3 storage).
        topics: the topic map (None = `DEFAULT_TOPICS`).
        hand: the HandSpec whose joints the haptics list (None: our hand).

    Returns:
        (arrays, info): arrays has the episode-schema keys rgb, depth, K, T_cam_palm, joint_pos, joint_vel,
        contact, force, ft_available, timestamps (s since the first colour frame) and, with ground truth,
        T_cam_obj; plus T_init (4, 4), the pose the track starts from. info: path, topics used, frame count,
        fps, whether ground truth and the palm transform were found, F/T dropouts per joint.

    Raises:
        InputError: naming the recording or topic: not a recording, missing topic, wrong message type or
        encoding, stamps going backwards, unsynchronised streams, image sizes that disagree.
    """
    from rosbags.highlevel import AnyReader, AnyReaderError

    from kinefuse.hand import load_hand

    topics = topics or DEFAULT_TOPICS
    hand = hand if hand is not None else load_hand()
    path = Path(path)
    where = str(path)
    if not path.exists():
        raise InputError(f"{where}: recording does not exist")
    if not is_recording(path):
        raise InputError(f"{where}: not a ROS 2 recording (an .mcap file or a rosbag2 folder)")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        files = sorted(path.glob("*.mcap"))
        if len(files) != 1:
            raise InputError(f"{where}: a bag folder without metadata.yaml needs exactly one .mcap file")
        path = files[0]  # a folder that lost its metadata.yaml: read its MCAP file directly
    J = hand.n_joints
    names = list(hand.joint_names)
    ft_joints = [j for j, m in zip(names, hand.ft_mask, strict=True) if m]
    wrench_topics = topics.wrench_topics(ft_joints)
    for j in wrench_topics:
        if j not in names:
            raise InputError(f"topic map: wrench joint {j!r} is not a joint of hand {hand.name}")
    required = {
        topics.color: IMAGE,
        topics.depth: IMAGE,
        topics.camera_info: CAMERA_INFO,
        topics.joint_states: JOINT_STATE,
        **({topics.contact: JOINT_STATE} if topics.contact else {}),
        **dict.fromkeys(wrench_topics.values(), WRENCH),
    }
    optional = {
        **({topics.ground_truth: POSE} if topics.ground_truth else {}),
        **({topics.initial_pose: POSE} if topics.initial_pose else {}),
        **({topics.tf_static: TF} if topics.tf_static else {}),
    }
    if topics.initial_pose:
        required[topics.initial_pose] = POSE
    try:
        reader = AnyReader([path], default_typestore=_typestore())
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as exc:
        raise InputError(f"{where}: unreadable ROS 2 recording ({exc})") from None
    try:
        present = {c.topic: c.msgtype for c in reader.connections}
        for topic, msgtype in {**optional, **required}.items():
            if topic not in present:
                if topic in required:
                    have = ", ".join(sorted(present)) or "none"
                    raise InputError(f"{where}: topic {topic} ({msgtype}) is missing (topics: {have})")
                continue
            if present[topic] != msgtype:
                raise InputError(f"{where}: topic {topic} is {present[topic]}, expected {msgtype}")
        wanted = {t: m for t, m in {**optional, **required}.items() if t in present}
        streams = {t: _Stream(t) for t in wanted}
        tf_edges: dict[str, tuple[str, np.ndarray]] = {}
        info_msg, depth_encoding = None, None
        conns = [c for c in reader.connections if c.topic in wanted]
        for conn, _, raw in reader.messages(connections=conns):
            topic = conn.topic
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except AnyReaderError as exc:
                raise InputError(f"{where}: topic {topic}: undecodable message ({exc})") from None
            if topic == topics.tf_static:
                for tr in msg.transforms:
                    tf_edges[tr.child_frame_id] = (tr.header.frame_id, _transform_matrix(tr.transform))
                continue
            stamp = _stamp_ns(msg.header)
            if topic == topics.camera_info:
                if info_msg is None:
                    info_msg = msg
                continue
            if topic == topics.color:
                value: Any = decode_colour(msg, topic)
            elif topic == topics.depth:
                value = decode_depth(msg, topic)
                depth_encoding = depth_encoding or msg.encoding
            elif wanted[topic] == POSE:
                value = _pose_matrix(msg.pose)
            elif wanted[topic] == WRENCH:
                f = msg.wrench.force
                value = np.array([f.x, f.y, f.z], dtype=np.float64)
            else:  # JointState
                value = (list(msg.name), np.asarray(msg.position), np.asarray(msg.velocity))
            streams[topic].add(stamp, value)
    finally:
        reader.close()

    col = streams[topics.color]
    if not col.stamps:
        raise InputError(f"{where}: topic {topics.color} has no messages")
    for topic in required:
        if topic != topics.camera_info and not streams[topic].stamps:
            raise InputError(f"{where}: topic {topic} has no messages")
    if info_msg is None:
        raise InputError(f"{where}: topic {topics.camera_info} has no messages")
    frames_ns = col.array()
    T = len(frames_ns)
    H, W = col.values[0].shape[:2]
    for t, img in enumerate(col.values):
        if img.shape[:2] != (H, W):
            raise InputError(
                f"{where}: topic {topics.color}: frame {t} is {img.shape[1]}x{img.shape[0]}, not {W}x{H}"
            )
    if (int(info_msg.height), int(info_msg.width)) != (H, W):
        raise InputError(
            f"{where}: topic {topics.camera_info} is for {info_msg.width}x{info_msg.height} images, "
            f"{topics.color} has {W}x{H}"
        )
    K = np.asarray(info_msg.k, dtype=np.float64).reshape(3, 3)

    # depth: nearest in time
    skew_ns = int(round(topics.max_image_skew_s * NS))
    dpick, dgap = _nearest(streams[topics.depth], frames_ns)
    bad = np.nonzero(dgap > skew_ns)[0]
    if bad.size:
        raise _unsynced(topics.depth, "depth image", int(bad[0]), frames_ns, topics.max_image_skew_s)
    depth = [streams[topics.depth].values[i] for i in dpick]
    for d in depth:
        if d.shape != (H, W):
            raise InputError(
                f"{where}: topic {topics.depth}: depth is {d.shape[1]}x{d.shape[0]}, colour {W}x{H} "
                "(record the depth aligned to colour)"
            )

    # haptics: latest at or before the frame
    age_ns = int(round(topics.max_age_s * NS))
    js = streams[topics.joint_states]
    idx, ok = _latest(js, frames_ns, age_ns)
    if not ok.all():
        raise _unsynced(topics.joint_states, "joint state", int(np.argmin(ok)), frames_ns, topics.max_age_s)
    joint_pos = np.zeros((T, J))
    joint_vel = np.zeros((T, J))
    have_vel = True
    order_cache: dict[tuple[str, ...], np.ndarray] = {}
    for t, i in enumerate(idx):
        msg_names, pos, vel = js.values[i]
        key = tuple(msg_names)
        if key not in order_cache:
            missing = [n for n in names if n not in msg_names]
            if missing:
                raise InputError(f"{where}: topic {topics.joint_states}: joint {missing[0]!r} is missing")
            order_cache[key] = np.array([msg_names.index(n) for n in names])
        o = order_cache[key]
        if len(pos) != len(msg_names):
            raise InputError(
                f"{where}: topic {topics.joint_states}: {len(pos)} positions for {len(msg_names)} names"
            )
        joint_pos[t] = pos[o]
        if len(vel) == len(msg_names):
            joint_vel[t] = vel[o]
        else:
            have_vel = False
    if not have_vel:  # no velocities recorded: finite differences at the camera rate
        ts = (frames_ns - frames_ns[0]) / NS
        joint_vel = np.gradient(joint_pos, ts, axis=0) if T > 1 else np.zeros_like(joint_pos)

    contact = np.zeros((T, J), np.uint8)
    if topics.contact:
        cs = streams[topics.contact]
        idx, ok = _latest(cs, frames_ns, age_ns)
        if not ok.all():
            raise _unsynced(
                topics.contact, "contact message", int(np.argmin(ok)), frames_ns, topics.max_age_s
            )
        for t, i in enumerate(idx):
            msg_names, pos, _ = cs.values[i]
            for n, v in zip(msg_names, pos, strict=False):
                if n not in names:
                    raise InputError(
                        f"{where}: topic {topics.contact}: {n!r} is not a joint of hand {hand.name}"
                    )
                contact[t, names.index(n)] = 1 if v > 0.5 else 0

    force = np.zeros((T, J, 3))
    ft_available = np.zeros((T, J), np.uint8)
    dropouts = {}
    for joint, topic in wrench_topics.items():
        j = names.index(joint)
        idx, ok = _latest(streams[topic], frames_ns, age_ns)
        f = np.stack(streams[topic].values)[idx]
        ok &= np.all(np.isfinite(f), axis=1)
        force[ok, j] = f[ok]
        ft_available[ok, j] = 1
        dropouts[joint] = int((~ok).sum())

    arrays: dict[str, np.ndarray] = {
        S.RGB: np.stack(col.values),
        S.DEPTH: np.stack(depth),
        S.K: K,
        S.JOINT_POS: joint_pos,
        S.JOINT_VEL: joint_vel,
        S.CONTACT: contact,
        S.FORCE: force,
        S.FT_AVAILABLE: ft_available,
        S.TIMESTAMPS: (frames_ns - frames_ns[0]) / NS,
    }
    has_gt = bool(
        topics.ground_truth and topics.ground_truth in streams and streams[topics.ground_truth].stamps
    )
    if has_gt:
        gt = streams[topics.ground_truth]
        pick, gap = _nearest(gt, frames_ns)
        bad = np.nonzero(gap > age_ns)[0]
        if bad.size:
            raise _unsynced(
                topics.ground_truth, "ground-truth pose", int(bad[0]), frames_ns, topics.max_age_s
            )
        arrays[S.T_CAM_OBJ] = np.stack([gt.values[i] for i in pick])
    if topics.initial_pose:
        arrays["T_init"] = streams[topics.initial_pose].values[0]
    elif has_gt:
        arrays["T_init"] = arrays[S.T_CAM_OBJ][0]
    else:
        raise InputError(
            f"{where}: no initial pose: record the ground-truth topic {topics.ground_truth} or set "
            "initial_pose in the topic map to a PoseStamped topic whose first message starts the track"
        )
    camera_frame = topics.camera_frame or info_msg.header.frame_id
    palm_frame = topics.palm_frame or hand.palm_link
    T_cam_palm = _tf_chain(tf_edges, camera_frame, palm_frame) if tf_edges else None
    arrays[S.T_CAM_PALM] = T_cam_palm if T_cam_palm is not None else np.eye(4)
    fps = float(NS / np.median(np.diff(frames_ns))) if T > 1 else 30.0
    info = {
        "recording": where,
        "frames": T,
        "fps": fps,
        "image_hw": [H, W],
        "depth_encoding": depth_encoding,
        "ground_truth": has_gt,
        "palm_from_tf": T_cam_palm is not None,
        "ft_dropouts": dropouts,
        "joint_vel": "recorded" if have_vel else "finite differences",
        "topics": {
            k: v for k, v in {**optional, **required}.items() if k in streams or k == topics.camera_info
        },
    }
    return arrays, info


def frames_of_recording(arrays: dict[str, np.ndarray]) -> list[dict]:
    """Per-frame dicts for `kinefuse.track.offline` (rgb, depth, K, T_cam_obj or None, haptics, timestamp)."""
    from kinefuse.data.haptics import haptic_tensors

    haptics = haptic_tensors(arrays)
    gt = arrays.get(S.T_CAM_OBJ)
    return [
        {
            "rgb": arrays[S.RGB][t],
            "depth": arrays[S.DEPTH][t],
            "K": arrays[S.K],
            "T_cam_obj": None if gt is None else gt[t],
            "haptics": haptics[t],
            "timestamp": float(arrays[S.TIMESTAMPS][t]),
        }
        for t in range(len(arrays[S.RGB]))
    ]


# ---- writing -----------------------------------------------------------------------------------------------
def _header(ts, stamp_ns: int, frame_id: str):
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    return Header(stamp=Time(sec=stamp_ns // NS, nanosec=stamp_ns % NS), frame_id=frame_id)


def _pose_msg(ts, T: np.ndarray):
    from scipy.spatial.transform import Rotation

    m = ts.types
    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    return m["geometry_msgs/msg/Pose"](
        position=m["geometry_msgs/msg/Point"](x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
        orientation=m["geometry_msgs/msg/Quaternion"](x=float(x), y=float(y), z=float(z), w=float(w)),
    )


def write_recording(
    arrays: dict[str, np.ndarray],
    out: str | os.PathLike,
    fmt: str = "mcap",
    depth_encoding: str = "32FC1",
    hand=None,
    topics: TopicMap | None = None,
) -> Path:
    """Write episode arrays (the HDF5 schema) as a ROS 2 recording on the topics of `topics`.

    Args:
        arrays: an episode's arrays (rgb, depth, K, T_cam_obj, T_cam_palm, joint_pos, joint_vel, contact,
            force, ft_available, timestamps).
        out: FILE.mcap (fmt "mcap") or a new folder (fmt "rosbag2": metadata.yaml + MCAP storage).
        depth_encoding: "32FC1" (metres, lossless) or "16UC1" (millimetres, rounded as a RealSense does).
        hand: the HandSpec of the joints (None: our hand).
        topics: the topic map to write (None: `DEFAULT_TOPICS`).

    Header stamps are EXPORT_START_NS + the episode's timestamps; every message of frame t carries frame t's
    stamp. A wrench with ft_available = 0 is written with NaN force (the reader's "no reading").
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    from kinefuse.fileio import temp_path_for
    from kinefuse.hand import load_hand

    if fmt not in ("mcap", "rosbag2"):
        raise InputError(f"--format {fmt!r}: expected mcap or rosbag2")
    if depth_encoding not in ("32FC1", "16UC1"):
        raise InputError(f"--depth-encoding {depth_encoding!r}: expected 32FC1 or 16UC1")
    topics = topics or DEFAULT_TOPICS
    hand = hand if hand is not None else load_hand()
    out = Path(out)
    if fmt == "mcap" and out.suffix != ".mcap":
        raise InputError(f"--out {out}: an MCAP recording must end in .mcap")
    if out.exists():
        raise InputError(f"--out {out}: exists already (choose a new name)")
    if not out.parent.is_dir():
        raise InputError(f"--out {out}: folder {out.parent} does not exist")
    names = list(hand.joint_names)
    if arrays[S.JOINT_POS].shape[1] != len(names):
        raise InputError(
            f"episode has {arrays[S.JOINT_POS].shape[1]} joints, hand {hand.name} has {len(names)}"
        )
    ft_joints = [
        j for j, m in zip(names, hand.ft_mask | arrays[S.FT_AVAILABLE].any(0).astype(bool), strict=True) if m
    ]
    contact_joints = [j for j, m in zip(names, hand.contact_mask, strict=True) if m]
    wrench_topics = topics.wrench_topics(ft_joints)
    kin = hand.kinematics
    child_link = {j: kin.links[kin.joint.index(j)] for j in ft_joints}  # the F/T frame
    ts = _typestore()
    m = ts.types
    Image, JointState = m[IMAGE], m[JOINT_STATE]
    rgb, depth = arrays[S.RGB], arrays[S.DEPTH]
    T, H, W = depth.shape
    K = np.asarray(arrays[S.K], dtype=np.float64)
    P = np.concatenate([K, np.zeros((3, 1))], axis=1)
    stamps = EXPORT_START_NS + np.round(np.asarray(arrays[S.TIMESTAMPS], np.float64) * NS).astype(np.int64)
    tmpdir = temp_path_for(out.with_suffix(""))  # a folder beside out; rosbags writes the bag in it
    try:
        tmpdir.mkdir()
    except OSError as exc:  # a read-only folder: name what the user gave, not the temporary
        raise InputError(f"--out {out}: folder {out.parent} is not writable ({exc.strerror})") from None
    tmp = tmpdir / out.stem  # the bag folder, holding metadata.yaml and STEM.mcap
    try:
        with Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP) as w:
            c = {
                "color": w.add_connection(topics.color, IMAGE, typestore=ts),
                "depth": w.add_connection(topics.depth, IMAGE, typestore=ts),
                "info": w.add_connection(topics.camera_info, CAMERA_INFO, typestore=ts),
                "joints": w.add_connection(topics.joint_states, JOINT_STATE, typestore=ts),
                "gt": w.add_connection(topics.ground_truth or "/tool/pose_gt", POSE, typestore=ts),
                "tf": w.add_connection(topics.tf_static or "/tf_static", TF, typestore=ts),
            }
            if topics.contact:
                c["contact"] = w.add_connection(topics.contact, JOINT_STATE, typestore=ts)
            wc = {j: w.add_connection(wrench_topics[j], WRENCH, typestore=ts) for j in ft_joints}

            def put(conn, msg, stamp):
                w.write(conn, int(stamp), ts.serialize_cdr(msg, conn.msgtype))

            s0 = int(stamps[0])
            tr = m["geometry_msgs/msg/TransformStamped"](
                header=_header(ts, s0, CAMERA_FRAME),
                child_frame_id=hand.palm_link,
                transform=m["geometry_msgs/msg/Transform"](
                    translation=m["geometry_msgs/msg/Vector3"](*map(float, arrays[S.T_CAM_PALM][:3, 3])),
                    rotation=_pose_msg(ts, arrays[S.T_CAM_PALM]).orientation,
                ),
            )
            put(c["tf"], m[TF](transforms=[tr]), s0)
            roi = m["sensor_msgs/msg/RegionOfInterest"](
                x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
            )
            info = m[CAMERA_INFO](
                header=_header(ts, s0, CAMERA_FRAME),
                height=H,
                width=W,
                distortion_model="plumb_bob",
                d=np.zeros(5),
                k=K.reshape(-1).copy(),
                r=np.eye(3).reshape(-1),
                p=P.reshape(-1).copy(),
                binning_x=0,
                binning_y=0,
                roi=roi,
            )
            empty = np.zeros(0)
            idx = [names.index(j) for j in contact_joints]
            for t in range(T):
                st = int(stamps[t])
                hdr = _header(ts, st, CAMERA_FRAME)
                put(
                    c["color"],
                    Image(hdr, H, W, "rgb8", 0, W * 3, np.ascontiguousarray(rgb[t]).reshape(-1)),
                    st,
                )
                if depth_encoding == "32FC1":
                    d = np.ascontiguousarray(depth[t], dtype="<f4").view(np.uint8).reshape(-1)
                    put(c["depth"], Image(hdr, H, W, "32FC1", 0, W * 4, d), st)
                else:
                    mm = np.clip(np.round(depth[t] * 1000.0), 0, 65535).astype("<u2")
                    put(c["depth"], Image(hdr, H, W, "16UC1", 0, W * 2, mm.view(np.uint8).reshape(-1)), st)
                info.header = hdr
                put(c["info"], info, st)
                put(
                    c["joints"],
                    JointState(
                        _header(ts, st, ""),
                        names,
                        arrays[S.JOINT_POS][t].astype(np.float64),
                        arrays[S.JOINT_VEL][t].astype(np.float64),
                        empty,
                    ),
                    st,
                )
                if topics.contact:
                    cv = arrays[S.CONTACT][t][idx].astype(np.float64)
                    put(c["contact"], JointState(_header(ts, st, ""), contact_joints, cv, empty, empty), st)
                for j, conn in wc.items():
                    ji = names.index(j)
                    f = arrays[S.FORCE][t, ji] if arrays[S.FT_AVAILABLE][t, ji] else np.full(3, np.nan)
                    wr = m["geometry_msgs/msg/Wrench"](
                        force=m["geometry_msgs/msg/Vector3"](*map(float, f)),
                        torque=m["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0),
                    )
                    put(conn, m[WRENCH](_header(ts, st, child_link[j]), wr), st)
                if S.T_CAM_OBJ in arrays and topics.ground_truth:
                    put(c["gt"], m[POSE](hdr, _pose_msg(ts, arrays[S.T_CAM_OBJ][t])), st)
        os.replace(tmp / f"{tmp.name}.mcap" if fmt == "mcap" else tmp, out)
    finally:
        with contextlib.suppress(FileNotFoundError):
            shutil.rmtree(tmpdir)
    return out


def export_episode(
    root: str | os.PathLike,
    episode: str | int | None,
    out: str | os.PathLike,
    fmt: str = "mcap",
    depth_encoding: str = "32FC1",
) -> Path:
    """`kinefuse data export`: one episode of a dataset folder (or an episode file) as a ROS 2 recording.

    With an AprilTag plate drawn in (`--tag-plate`): `kinefuse.track.apriltag.export_episode_with_plate`.
    """
    from kinefuse.data.io import episode_hand, read_episode
    from kinefuse.data.show import resolve_episode

    path = resolve_episode(root, episode)
    arrays, attrs = read_episode(path)
    hand = episode_hand(path, attrs, check_urdf=False)  # the joint names of its haptics
    return write_recording(arrays, out, fmt=fmt, depth_encoding=depth_encoding, hand=hand)

"""Reading a recording: open it, check its topics, decode the messages, align them to the camera frames."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kinefuse import schema as S
from kinefuse.data.ros.align import (
    _align_contact,
    _align_depth,
    _align_ground_truth,
    _align_joints,
    _align_wrenches,
    _Stream,
    _tf_chain,
)
from kinefuse.data.ros.decode import (
    _pose_matrix,
    _stamp_ns,
    _transform_matrix,
    _typestore,
    decode_colour,
    decode_depth,
)
from kinefuse.data.ros.topics import (
    CAMERA_INFO,
    DEFAULT_TOPICS,
    IMAGE,
    JOINT_STATE,
    NS,
    POSE,
    TF,
    WRENCH,
    TopicMap,
)
from kinefuse.errors import InputError


def is_recording(path: str | os.PathLike) -> bool:
    """True for an MCAP file or a rosbag2 folder (a folder with metadata.yaml or an .mcap/.db3 file)."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file() or any(p.glob("*.mcap")) or any(p.glob("*.db3"))
    return p.suffix in (".mcap", ".db3")


@dataclass
class _Messages:
    """What a recording holds on the wanted topics: a stream of decoded values per topic, the static tf
    edges {child: (parent, T_parent_child)}, the first CameraInfo and the depth's encoding."""

    streams: dict[str, _Stream]
    tf_edges: dict[str, tuple[str, np.ndarray]] = field(default_factory=dict)
    info_msg: Any = None
    depth_encoding: str | None = None

    def add(self, topics: TopicMap, topic: str, msgtype: str, msg) -> None:
        """Decode one message of `topic` into its stream (or the tf edges, or the CameraInfo)."""
        if topic == topics.tf_static:
            for tr in msg.transforms:
                self.tf_edges[tr.child_frame_id] = (tr.header.frame_id, _transform_matrix(tr.transform))
            return
        stamp = _stamp_ns(msg.header)
        if topic == topics.camera_info:
            if self.info_msg is None:
                self.info_msg = msg
            return
        if topic == topics.color:
            value: Any = decode_colour(msg, topic)
        elif topic == topics.depth:
            value = decode_depth(msg, topic)
            self.depth_encoding = self.depth_encoding or msg.encoding
        elif msgtype == POSE:
            value = _pose_matrix(msg.pose)
        elif msgtype == WRENCH:
            f = msg.wrench.force
            value = np.array([f.x, f.y, f.z], dtype=np.float64)
        else:  # JointState
            value = (list(msg.name), np.asarray(msg.position), np.asarray(msg.velocity))
        self.streams[topic].add(stamp, value)


def _recording_path(path: str | os.PathLike) -> tuple[Path, str]:
    """(the file or bag folder to open, the recording's name for messages)."""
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
    return path, where


def _expected_topics(
    topics: TopicMap, wrench_topics: dict[str, str]
) -> tuple[dict[str, str], dict[str, str]]:
    """({topic: message type} a recording must have, {topic: message type} it may have)."""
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
    return required, optional


def _present_topics(
    where: str, present: dict[str, str], required: dict[str, str], optional: dict[str, str]
) -> dict[str, str]:
    """{topic: message type} of the expected topics the recording has; a required one missing or a topic of
    the wrong type is an error."""
    for topic, msgtype in {**optional, **required}.items():
        if topic not in present:
            if topic in required:
                have = ", ".join(sorted(present)) or "none"
                raise InputError(f"{where}: topic {topic} ({msgtype}) is missing (topics: {have})")
            continue
        if present[topic] != msgtype:
            raise InputError(f"{where}: topic {topic} is {present[topic]}, expected {msgtype}")
    return {t: m for t, m in {**optional, **required}.items() if t in present}


def _read_messages(
    path: Path, where: str, topics: TopicMap, required: dict[str, str], optional: dict[str, str]
) -> _Messages:
    """Every message of the expected topics the recording has, decoded, in the recording's order."""
    from rosbags.highlevel import AnyReader, AnyReaderError

    try:
        reader = AnyReader([path], default_typestore=_typestore())
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as exc:
        raise InputError(f"{where}: unreadable ROS 2 recording ({exc})") from None
    try:
        present = {c.topic: c.msgtype for c in reader.connections}
        wanted = _present_topics(where, present, required, optional)
        got = _Messages({t: _Stream(t) for t in wanted})
        conns = [c for c in reader.connections if c.topic in wanted]
        for conn, _, raw in reader.messages(connections=conns):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except AnyReaderError as exc:
                raise InputError(f"{where}: topic {conn.topic}: undecodable message ({exc})") from None
            got.add(topics, conn.topic, wanted[conn.topic], msg)
    finally:
        reader.close()
    return got


def _camera_frames(
    where: str, topics: TopicMap, required: dict[str, str], got: _Messages
) -> tuple[np.ndarray, tuple[int, int], np.ndarray]:
    """(the colour frames' stamps (ns), their (H, W), K) once every required topic has messages and the
    colour frames and the CameraInfo agree on the image size."""
    col = got.streams[topics.color]
    if not col.stamps:
        raise InputError(f"{where}: topic {topics.color} has no messages")
    for topic in required:
        if topic != topics.camera_info and not got.streams[topic].stamps:
            raise InputError(f"{where}: topic {topic} has no messages")
    info_msg = got.info_msg
    if info_msg is None:
        raise InputError(f"{where}: topic {topics.camera_info} has no messages")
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
    return col.array(), (H, W), np.asarray(info_msg.k, dtype=np.float64).reshape(3, 3)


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
    from kinefuse.hand import load_hand

    topics = topics or DEFAULT_TOPICS
    hand = hand if hand is not None else load_hand()
    path, where = _recording_path(path)
    names = list(hand.joint_names)
    ft_joints = [j for j, m in zip(names, hand.ft_mask, strict=True) if m]
    wrench_topics = topics.wrench_topics(ft_joints)
    for j in wrench_topics:
        if j not in names:
            raise InputError(f"topic map: wrench joint {j!r} is not a joint of hand {hand.name}")
    required, optional = _expected_topics(topics, wrench_topics)
    got = _read_messages(path, where, topics, required, optional)
    streams = got.streams

    # align to the colour frames: depth nearest in time, haptics the latest at or before the frame
    frames_ns, (H, W), K = _camera_frames(where, topics, required, got)
    T = len(frames_ns)
    depth = _align_depth(where, topics, streams[topics.depth], frames_ns, (H, W))
    joint_pos, joint_vel, have_vel = _align_joints(
        where, topics, streams[topics.joint_states], frames_ns, names
    )
    contact = np.zeros((T, len(names)), np.uint8)
    if topics.contact:
        contact = _align_contact(where, topics, streams[topics.contact], frames_ns, names, hand.name)
    force, ft_available, dropouts = _align_wrenches(topics, streams, wrench_topics, frames_ns, names)
    arrays: dict[str, np.ndarray] = {
        S.RGB: np.stack(streams[topics.color].values),
        S.DEPTH: np.stack(depth),
        S.K: K,
        S.JOINT_POS: joint_pos,
        S.JOINT_VEL: joint_vel,
        S.CONTACT: contact,
        S.FORCE: force,
        S.FT_AVAILABLE: ft_available,
        S.TIMESTAMPS: (frames_ns - frames_ns[0]) / NS,
    }

    # the tool's pose (ground truth, where the track starts) and the palm's
    has_gt = bool(
        topics.ground_truth and topics.ground_truth in streams and streams[topics.ground_truth].stamps
    )
    if has_gt:
        arrays[S.T_CAM_OBJ] = _align_ground_truth(topics, streams[topics.ground_truth], frames_ns)
    if topics.initial_pose:
        arrays["T_init"] = streams[topics.initial_pose].values[0]
    elif has_gt:
        arrays["T_init"] = arrays[S.T_CAM_OBJ][0]
    else:
        raise InputError(
            f"{where}: no initial pose: record the ground-truth topic {topics.ground_truth} or set "
            "initial_pose in the topic map to a PoseStamped topic whose first message starts the track"
        )
    camera_frame = topics.camera_frame or got.info_msg.header.frame_id
    palm_frame = topics.palm_frame or hand.palm_link
    T_cam_palm = _tf_chain(got.tf_edges, camera_frame, palm_frame) if got.tf_edges else None
    arrays[S.T_CAM_PALM] = T_cam_palm if T_cam_palm is not None else np.eye(4)

    info = {
        "recording": where,
        "frames": T,
        "fps": float(NS / np.median(np.diff(frames_ns))) if T > 1 else 30.0,
        "image_hw": [H, W],
        "depth_encoding": got.depth_encoding,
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
    """Per-frame dicts for `kinefuse.tracktools.offline` (rgb, depth, K, T_cam_obj or None, haptics,
    timestamp)."""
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

"""Writing a recording: episode arrays (the HDF5 schema) as ROS 2 messages, an MCAP file or a bag folder."""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path

import numpy as np

from kinefuse import schema as S
from kinefuse.data.ros.decode import _typestore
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

EXPORT_START_NS = 1_700_000_000 * NS  # header stamp of frame 0 in exported recordings (a fixed epoch time)
CAMERA_FRAME = "camera_color_optical_frame"  # frame_id written by the exporter (RealSense's name)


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


def _tf_static_msg(ts, T_cam_palm: np.ndarray, palm_link: str, stamp_ns: int):
    """The /tf_static message: one transform, camera -> palm."""
    m = ts.types
    tr = m["geometry_msgs/msg/TransformStamped"](
        header=_header(ts, stamp_ns, CAMERA_FRAME),
        child_frame_id=palm_link,
        transform=m["geometry_msgs/msg/Transform"](
            translation=m["geometry_msgs/msg/Vector3"](*map(float, T_cam_palm[:3, 3])),
            rotation=_pose_msg(ts, T_cam_palm).orientation,
        ),
    )
    return m[TF](transforms=[tr])


def _camera_info_msg(ts, K: np.ndarray, H: int, W: int, stamp_ns: int):
    """A CameraInfo of an undistorted H x W camera with intrinsics K (P = [K | 0])."""
    m = ts.types
    P = np.concatenate([K, np.zeros((3, 1))], axis=1)
    roi = m["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return m[CAMERA_INFO](
        header=_header(ts, stamp_ns, CAMERA_FRAME),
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


def _image_msgs(ts, hdr, rgb: np.ndarray, depth: np.ndarray, depth_encoding: str):
    """(colour Image, rgb8; depth Image, 32FC1 in metres or 16UC1 in millimetres) of one frame."""
    Image = ts.types[IMAGE]
    H, W = depth.shape
    colour = Image(hdr, H, W, "rgb8", 0, W * 3, np.ascontiguousarray(rgb).reshape(-1))
    if depth_encoding == "32FC1":
        d = np.ascontiguousarray(depth, dtype="<f4").view(np.uint8).reshape(-1)
        return colour, Image(hdr, H, W, "32FC1", 0, W * 4, d)
    mm = np.clip(np.round(depth * 1000.0), 0, 65535).astype("<u2")
    return colour, Image(hdr, H, W, "16UC1", 0, W * 2, mm.view(np.uint8).reshape(-1))


def _wrench_msg(ts, hdr, force: np.ndarray):
    """A WrenchStamped with `force` and zero torque."""
    m = ts.types
    wr = m["geometry_msgs/msg/Wrench"](
        force=m["geometry_msgs/msg/Vector3"](*map(float, force)),
        torque=m["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0),
    )
    return m[WRENCH](hdr, wr)


def _check_out(out: Path, fmt: str) -> None:
    """The output path is new, in an existing folder, and an MCAP file ends in .mcap."""
    if fmt == "mcap" and out.suffix != ".mcap":
        raise InputError(f"--out {out}: an MCAP recording must end in .mcap")
    if out.exists():
        raise InputError(f"--out {out}: exists already (choose a new name)")
    if not out.parent.is_dir():
        raise InputError(f"--out {out}: folder {out.parent} does not exist")


def _write_messages(
    w, ts, arrays: dict[str, np.ndarray], hand, topics: TopicMap, ft_joints: list[str], depth_encoding: str
) -> None:
    """Every message of the episode onto the open rosbags Writer `w`: /tf_static once, then per frame the
    colour, depth, CameraInfo, joint states, contact, wrenches and ground-truth pose, all on its stamp."""
    m = ts.types
    JointState = m[JOINT_STATE]
    names = list(hand.joint_names)
    contact_joints = [j for j, on in zip(names, hand.contact_mask, strict=True) if on]
    wrench_topics = topics.wrench_topics(ft_joints)
    kin = hand.kinematics
    child_link = {j: kin.links[kin.joint.index(j)] for j in ft_joints}  # the F/T frame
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

    depth = arrays[S.DEPTH]
    T, H, W = depth.shape
    stamps = EXPORT_START_NS + np.round(np.asarray(arrays[S.TIMESTAMPS], np.float64) * NS).astype(np.int64)
    s0 = int(stamps[0])
    put(c["tf"], _tf_static_msg(ts, arrays[S.T_CAM_PALM], hand.palm_link, s0), s0)
    info = _camera_info_msg(ts, np.asarray(arrays[S.K], dtype=np.float64), H, W, s0)
    empty = np.zeros(0)
    idx = [names.index(j) for j in contact_joints]
    for t in range(T):
        st = int(stamps[t])
        hdr = _header(ts, st, CAMERA_FRAME)
        colour_msg, depth_msg = _image_msgs(ts, hdr, arrays[S.RGB][t], depth[t], depth_encoding)
        put(c["color"], colour_msg, st)
        put(c["depth"], depth_msg, st)
        info.header = hdr
        put(c["info"], info, st)
        pos, vel = arrays[S.JOINT_POS][t].astype(np.float64), arrays[S.JOINT_VEL][t].astype(np.float64)
        put(c["joints"], JointState(_header(ts, st, ""), names, pos, vel, empty), st)
        if topics.contact:
            cv = arrays[S.CONTACT][t][idx].astype(np.float64)
            put(c["contact"], JointState(_header(ts, st, ""), contact_joints, cv, empty, empty), st)
        for j, conn in wc.items():
            ji = names.index(j)
            f = arrays[S.FORCE][t, ji] if arrays[S.FT_AVAILABLE][t, ji] else np.full(3, np.nan)
            put(conn, _wrench_msg(ts, _header(ts, st, child_link[j]), f), st)
        if S.T_CAM_OBJ in arrays and topics.ground_truth:
            put(c["gt"], m[POSE](hdr, _pose_msg(ts, arrays[S.T_CAM_OBJ][t])), st)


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
    _check_out(out, fmt)
    names = list(hand.joint_names)
    if arrays[S.JOINT_POS].shape[1] != len(names):
        raise InputError(
            f"episode has {arrays[S.JOINT_POS].shape[1]} joints, hand {hand.name} has {len(names)}"
        )
    ft_joints = [
        j for j, m in zip(names, hand.ft_mask | arrays[S.FT_AVAILABLE].any(0).astype(bool), strict=True) if m
    ]
    tmpdir = temp_path_for(out.with_suffix(""))  # a folder beside out; rosbags writes the bag in it
    try:
        tmpdir.mkdir()
    except OSError as exc:  # a read-only folder: name what the user gave, not the temporary
        raise InputError(f"--out {out}: folder {out.parent} is not writable ({exc.strerror})") from None
    tmp = tmpdir / out.stem  # the bag folder, holding metadata.yaml and STEM.mcap
    try:
        with Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP) as w:
            _write_messages(w, _typestore(), arrays, hand, topics, ft_joints, depth_encoding)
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

    With an AprilTag plate drawn in (`--tag-plate`): `kinefuse.tracktools.apriltag.export_episode_with_plate`.
    """
    from kinefuse.data.io import episode_hand, read_episode
    from kinefuse.data.show import resolve_episode

    path = resolve_episode(root, episode)
    arrays, attrs = read_episode(path)
    hand = episode_hand(path, attrs, check_urdf=False)  # the joint names of its haptics
    return write_recording(arrays, out, fmt=fmt, depth_encoding=depth_encoding, hand=hand)

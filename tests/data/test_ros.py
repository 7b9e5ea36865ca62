"""ROS 2 recordings: export an episode to MCAP / rosbag2, read it back, time alignment and bad recordings."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from kinefuse import schema as S
from kinefuse.cli.main import main
from kinefuse.data import io, ros
from kinefuse.errors import InputError

ROUND_TRIP_KEYS = (S.RGB, S.DEPTH, S.K, S.JOINT_POS, S.JOINT_VEL, S.CONTACT, S.FORCE, S.FT_AVAILABLE)


def rewrite(src, dst, edit):
    """Copy recording `src` to MCAP file `dst`, passing each (topic, stamp_ns, msg) through `edit`.

    `edit` returns a new (stamp_ns, msg), or None to drop the message.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = ros._typestore()
    tmp = dst.parent / (dst.stem + "-bag")
    with (
        AnyReader([src], default_typestore=ts) as r,
        Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP) as w,
    ):
        conns = {}  # added on a topic's first message: a topic whose messages are all dropped is absent
        for conn, stamp, raw in r.messages():
            out = edit(conn.topic, stamp, r.deserialize(raw, conn.msgtype))
            if out is not None:
                if conn.topic not in conns:
                    conns[conn.topic] = w.add_connection(conn.topic, conn.msgtype, typestore=ts)
                w.write(conns[conn.topic], out[0], ts.serialize_cdr(out[1], conn.msgtype))
    (tmp / f"{tmp.name}.mcap").rename(dst)
    return dst


@pytest.fixture
def recording(tmp_path, fake_episode):
    arrays, _ = fake_episode(seed=5, T=6)
    return arrays, ros.write_recording(arrays, tmp_path / "ep.mcap")


def _set_stamp(msg, ns):
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns // ros.NS, ns % ros.NS
    return msg


def test_mcap_round_trip_is_exact(recording):
    arrays, path = recording
    back, info = ros.read_recording(path)
    for key in ROUND_TRIP_KEYS:
        assert back[key].dtype.kind == arrays[key].dtype.kind, key
        np.testing.assert_array_equal(back[key], arrays[key], err_msg=key)
    np.testing.assert_allclose(back[S.TIMESTAMPS], arrays[S.TIMESTAMPS], atol=1e-9)  # ns stamps
    np.testing.assert_allclose(back[S.T_CAM_OBJ], arrays[S.T_CAM_OBJ], atol=1e-12)  # via quaternions
    np.testing.assert_allclose(back[S.T_CAM_PALM], arrays[S.T_CAM_PALM], atol=1e-12)  # via /tf_static
    np.testing.assert_array_equal(back["T_init"], back[S.T_CAM_OBJ][0])
    assert info["frames"] == 6 and abs(info["fps"] - 30.0) < 1e-3 and info["ground_truth"]
    assert info["palm_from_tf"] and info["depth_encoding"] == "32FC1"
    # the haptic tensors (tau history) built from the recording equal the HDF5 episode's
    from kinefuse.data.haptics import haptic_tensors

    np.testing.assert_array_equal(haptic_tensors(back), haptic_tensors(arrays))


@pytest.mark.slow
def test_rosbag2_folder_with_16bit_depth(tmp_path, fake_episode):
    arrays, _ = fake_episode(seed=6, T=4)
    bag = ros.write_recording(arrays, tmp_path / "bag", fmt="rosbag2", depth_encoding="16UC1")
    assert (bag / "metadata.yaml").is_file() and (bag / "bag.mcap").is_file()
    assert ros.is_recording(bag) and not list(tmp_path.glob(".*"))  # no temporary left behind
    back, info = ros.read_recording(bag)
    assert info["depth_encoding"] == "16UC1"
    np.testing.assert_allclose(back[S.DEPTH], arrays[S.DEPTH], atol=0.5e-3 + 1e-6)  # millimetre rounding
    np.testing.assert_array_equal(back[S.RGB], arrays[S.RGB])


def test_haptics_align_to_camera_frames(tmp_path, recording):
    """Shifted joint-state stamps and a stopped F/T sensor: each frame takes the latest sample before it."""
    arrays, path = recording
    start = ros.EXPORT_START_NS

    def edit(topic, stamp, msg):
        if topic.startswith("/camera/") and stamp == start:
            return None  # drop camera frame 0 (it would have no joint state at or before it)
        if topic == "/joint_states":  # each joint state 10 ms late: frame t then sees message t - 1
            return stamp + 10_000_000, _set_stamp(msg, stamp + 10_000_000)
        if topic == "/hand/ft/index_joint_3" and stamp > start:
            return None  # the F/T sensor stops after frame 0: a dropout once stale, not an error
        return stamp, msg

    back, info = ros.read_recording(rewrite(path, tmp_path / "late.mcap", edit))
    assert info["frames"] == 5
    np.testing.assert_allclose(
        back[S.TIMESTAMPS], arrays[S.TIMESTAMPS][1:] - arrays[S.TIMESTAMPS][1], atol=1e-9
    )
    np.testing.assert_array_equal(back[S.JOINT_POS], arrays[S.JOINT_POS][:-1])  # one message older
    # frame 0's reading is held while at most max_age_s = 0.1 s old (frames 1-3 at 33, 67, 100 ms), then
    # the sensor counts as failed (ft_available 0, force 0)
    np.testing.assert_array_equal(back[S.FT_AVAILABLE][:, 3], [1, 1, 1, 0, 0])
    np.testing.assert_array_equal(back[S.FORCE][:3, 3], np.tile(arrays[S.FORCE][0, 3], (3, 1)))
    assert not back[S.FORCE][3:, 3].any() and info["ft_dropouts"]["index_joint_3"] == 2


def test_nan_wrench_is_no_reading(tmp_path, fake_episode):
    arrays, _ = fake_episode(seed=7, T=4)
    arrays[S.FT_AVAILABLE][2, 3] = 0
    arrays[S.FORCE][2, 3] = 0.0
    back, _ = ros.read_recording(ros.write_recording(arrays, tmp_path / "nan.mcap"))
    np.testing.assert_array_equal(back[S.FT_AVAILABLE], arrays[S.FT_AVAILABLE])
    np.testing.assert_array_equal(back[S.FORCE], arrays[S.FORCE])


@pytest.mark.slow
def test_topic_map_file(tmp_path, fake_episode):
    arrays, _ = fake_episode(seed=8, T=3)
    topics = replace(
        ros.DEFAULT_TOPICS, color="/rs/color", joint_states="/allegro/joints", wrench="/ft/{joint}"
    )
    path = ros.write_recording(arrays, tmp_path / "custom.mcap", topics=topics)
    with pytest.raises(InputError, match="topic /camera/color/image_raw .* is missing"):
        ros.read_recording(path)
    yaml = tmp_path / "map.yaml"
    yaml.write_text("color: /rs/color\njoint_states: /allegro/joints\nwrench: /ft/{joint}\nmax_age_s: 0.05\n")
    m = ros.load_topic_map(yaml)
    assert m.color == "/rs/color" and m.max_age_s == 0.05 and m.depth == ros.DEFAULT_TOPICS.depth
    back, _ = ros.read_recording(path, m)
    np.testing.assert_array_equal(back[S.FORCE], arrays[S.FORCE])
    js = tmp_path / "map.json"
    js.write_text(json.dumps({"color": "/rs/color", "wrench": {"index_joint_3": "/ft/index_joint_3"}}))
    assert ros.load_topic_map(js).wrench_topics([]) == {"index_joint_3": "/ft/index_joint_3"}
    for text, match in (
        ("colour: /x\n", "unknown key 'colour'"),
        ("max_age_s: -1\n", "max_age_s must be a number > 0"),
        ("color: [1, 2]\n", "color must be a topic name"),
        ("color: [unclosed\n", "not valid YAML"),
    ):
        yaml.write_text(text)
        with pytest.raises(InputError, match=match):
            ros.load_topic_map(yaml)


@pytest.mark.slow
def test_no_ground_truth_needs_an_initial_pose(tmp_path, recording):
    arrays, path = recording
    no_gt = ros.load_topic_map(None)
    with pytest.raises(InputError, match="no initial pose"):
        ros.read_recording(path, replace(no_gt, ground_truth=None))
    back, info = ros.read_recording(path, replace(no_gt, ground_truth=None, initial_pose="/tool/pose_gt"))
    assert S.T_CAM_OBJ not in back and not info["ground_truth"]
    np.testing.assert_allclose(back["T_init"], arrays[S.T_CAM_OBJ][0], atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize(
    "case, match",
    [
        ("missing", r"topic /hand/contact \(sensor_msgs/msg/JointState\) is missing"),
        ("encoding", r"topic /camera/color/image_raw: colour encoding 'yuv422' not supported"),
        ("depth_encoding", r"depth encoding '8UC1' not supported"),
        ("backwards", r"topic /joint_states: header stamp of message 3 .* is not after the previous one"),
        ("unsynced", r"topic /joint_states: no joint state within 100 ms of camera frame 0"),
        ("depth_skew", r"no depth image within 5 ms of camera frame 1"),
        ("joint", r"joint 'thumb_joint_3' is missing"),
    ],
)
def test_bad_recordings_are_refused(tmp_path, recording, case, match):
    _, path = recording
    period = 33_333_333  # ns between exported frames (rounded)

    def edit(topic, stamp, msg):
        if case == "missing" and topic == "/hand/contact":
            return None
        if case == "encoding" and topic == "/camera/color/image_raw":
            msg.encoding = "yuv422"
        if case == "depth_encoding" and topic.endswith("depth_to_color/image_raw"):
            msg.encoding = "8UC1"
        if case == "backwards" and topic == "/joint_states" and stamp == ros.EXPORT_START_NS + 100_000_000:
            _set_stamp(msg, stamp - 2 * period)
        if case == "unsynced" and topic == "/joint_states":
            _set_stamp(msg, stamp + 5 * period)
        if (
            case == "depth_skew"
            and topic.endswith("depth_to_color/image_raw")
            and stamp > ros.EXPORT_START_NS
        ):
            _set_stamp(msg, stamp + 20_000_000)
        if case == "joint" and topic == "/joint_states":
            msg.name, msg.position, msg.velocity = msg.name[:-1], msg.position[:-1], msg.velocity[:-1]
        return stamp, msg

    bad = rewrite(path, tmp_path / "bad.mcap", edit)
    with pytest.raises(InputError, match=match):
        ros.read_recording(bad)


def test_not_a_recording(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        ros.read_recording(tmp_path / "none.mcap")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(InputError, match="unreadable ROS 2 recording"):
        ros.read_recording(tmp_path / "junk.mcap")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="not a ROS 2 recording"):
        ros.read_recording(tmp_path / "empty")
    with pytest.raises(InputError, match="unreadable ROS 2 recording"):
        ros.read_recording(tmp_path)  # a folder with one (bad) .mcap and no metadata.yaml: read the file


@pytest.mark.slow
def test_cli_export_and_bad_output(tmp_path, fake_dataset, capsys):
    out = tmp_path / "e.mcap"
    assert main(["data", "export", str(fake_dataset), "--episode", "train_00001", "--out", str(out)]) == 0
    arrays, _ = io.read_episode(fake_dataset / "train_00001.h5")
    back, _ = ros.read_recording(out)
    np.testing.assert_array_equal(back[S.RGB], arrays[S.RGB])
    capsys.readouterr()
    assert main(["data", "export", str(fake_dataset), "--episode", "train_00001", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "exists already" in err and len(err.splitlines()) == 1
    bad = ["data", "export", str(fake_dataset), "--episode", "0", "--out", str(tmp_path / "e.bag")]
    assert main(bad) == 2 and "must end in .mcap" in capsys.readouterr().err

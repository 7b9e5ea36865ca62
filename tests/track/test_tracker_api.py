"""Tracker API: image size from the first frame, validated K, typed errors for every bad argument, a pose
behind the camera refused at reset, and a refused frame that changes nothing (issue 16)."""

import numpy as np
import pytest

from kinefuse.data.dataset import FrameDataset, episode_frames
from kinefuse.errors import InputError
from kinefuse.track.config import TrackerConfig
from kinefuse.track.inputs import HapticRecord, TrackerInputError, check_K
from kinefuse.track.tracker import Tracker


@pytest.fixture(scope="module")
def episode(tiny_data, tiny_run):
    ep = FrameDataset(tiny_data, split="test").episodes[0]
    frames = list(episode_frames(ep["path"]))
    return tiny_run, frames


def _record(fr):
    h = fr["haptics"][:, -1]
    return HapticRecord(h[:, 0], h[:, 1], h[:, 2], h[:, 3:6], h[:, 6])


@pytest.fixture()
def trk(episode):
    run, frames = episode
    t = Tracker.from_run(run, K=frames[0]["K"])
    t.reset(frames[0]["T_cam_obj"])
    return t


def _centre_K(w, h, f=100.0):
    return np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]])


@pytest.mark.slow
def test_readme_example_with_the_principal_point_at_the_image_centre():
    """The README's Python example as written, on 640x480 frames with cx = W/2, cy = H/2."""
    from kinefuse.hand import load_hand

    K = np.array([[615.0, 0, 320], [0, 615.0, 240], [0, 0, 1]])
    T_cam_obj_initial = np.eye(4)
    T_cam_obj_initial[:3, 3] = (0.0, 0.0, 0.3)
    J = load_hand().n_joints
    z = np.zeros(J)
    stream = [
        (
            np.zeros((480, 640, 3), np.uint8),
            np.full((480, 640), 0.5, np.float32),
            z,
            z,
            z,
            np.zeros((J, 3)),
            z,
            t,
        )
        for t in (0.0, 1 / 30)
    ]
    tracker = Tracker.from_run("kinefuse-cpu", K=K)
    tracker.reset(T_cam_obj_initial)
    for rgb, depth_m, q, qd, contact, force, ft, t in stream:
        out = tracker.update(rgb, depth_m, HapticRecord(q, qd, contact, force, ft), timestamp=t)
        assert out.T_cam_obj.shape == (4, 4) and np.all(np.isfinite(out.T_cam_obj))
    assert tracker.image_hw == (480, 640)


@pytest.mark.slow
def test_image_size_comes_from_the_first_frame_and_later_frames_must_match(trk, episode):
    _, frames = episode
    fr = frames[0]
    assert trk.image_hw is None
    trk.update(fr["rgb"], fr["depth"], _record(fr), 0.0)
    assert trk.image_hw == fr["rgb"].shape[:2]
    with pytest.raises(TrackerInputError, match="rgb: expected"):
        trk.update(fr["rgb"][:-2], fr["depth"][:-2], _record(fr), 1.0)


@pytest.mark.parametrize(
    "K, match",
    [
        (np.array([[100.0, 0, -10], [0, 100, 36], [0, 0, 1]]), "principal point .* negative"),
        (np.diag([100.0, -100, 1]), "positive fx, fy"),
        (np.array([[100.0, 0, 48], [5, 100, 36], [0, 0, 1]]), r"\[0, fy, cy\]"),
        (np.eye(4), "3x3"),
        ("eye", "expected 3x3 intrinsics, got str"),
        (None, "required"),
    ],
)
def test_bad_intrinsics_are_refused_when_the_tracker_is_built(episode, K, match):
    run, _ = episode
    with pytest.raises(TrackerInputError, match=match):
        Tracker.from_run(run, K=K)


@pytest.mark.slow
def test_principal_point_outside_the_image_is_refused(episode):
    run, frames = episode
    with pytest.raises(TrackerInputError, match="outside the 96x72"):
        Tracker.from_run(run, K=_centre_K(640, 480), image_hw=(72, 96))
    trk = Tracker.from_run(run, K=_centre_K(640, 480))  # size unknown until the first frame
    trk.reset(frames[0]["T_cam_obj"])
    fr = frames[0]
    with pytest.raises(TrackerInputError, match="K: principal point .* outside the 96x72 first frame"):
        trk.update(fr["rgb"], fr["depth"], _record(fr), 0.0)
    assert trk.image_hw is None
    assert check_K(_centre_K(96, 72), (72, 96)).shape == (3, 3)


@pytest.mark.slow
@pytest.mark.parametrize(
    "kw, match",
    [
        ({"iterations": 2.7}, "iterations: expected an integer"),
        ({"iterations": 0}, "iterations: expected an integer >= 1"),
        ({"iterations": True}, "iterations"),
        ({"image_hw": (72,)}, "image_hw"),
        ({"image_hw": (72.5, 96)}, "image_hw"),
        ({"image_hw": "72x96"}, "image_hw"),
    ],
)
def test_bad_constructor_arguments(episode, kw, match):
    run, frames = episode
    with pytest.raises(TrackerInputError, match=match):
        if "iterations" in kw:  # an option: TrackerConfig checks it
            Tracker.from_run(run, K=frames[0]["K"], config=TrackerConfig(**kw))
        else:
            Tracker.from_run(run, K=frames[0]["K"], **kw)


@pytest.mark.slow
@pytest.mark.parametrize(
    "timestamp",
    [None, "0.5", np.array([0.1, 0.2]), True, float("inf"), [0.1]],
)
def test_bad_timestamps_are_typed_input_errors(trk, episode, timestamp):
    fr = episode[1][0]
    with pytest.raises(TrackerInputError, match="timestamp"):
        trk.update(fr["rgb"], fr["depth"], _record(fr), timestamp)
    assert trk.clock.last is None


@pytest.mark.slow
def test_numpy_scalar_timestamps_are_accepted(trk, episode):
    fr = episode[1][0]
    trk.update(fr["rgb"], fr["depth"], _record(fr), np.float32(0.5))
    trk.update(fr["rgb"], fr["depth"], _record(fr), np.array(0.6))
    trk.update(fr["rgb"], fr["depth"], _record(fr), np.int64(1))
    assert trk.clock.last == 1.0


@pytest.mark.slow
@pytest.mark.parametrize(
    "haptics, match",
    [
        ({"joint_pos": np.zeros(16)}, "haptics: expected a HapticRecord.*got dict"),
        ((np.zeros(16),) * 5, "haptics: expected a HapticRecord.*got tuple"),
        (np.zeros((16, 7)), "haptics: expected a HapticRecord.*got ndarray"),
    ],
)
def test_haptics_of_the_wrong_type_are_refused(trk, episode, haptics, match):
    fr = episode[1][0]
    with pytest.raises(TrackerInputError, match=match):
        trk.update(fr["rgb"], fr["depth"], haptics, 0.0)


def test_ragged_haptic_field_is_an_input_error(trk, episode):
    fr = episode[1][0]
    r = _record(fr)
    bad = HapticRecord([[0.1], [0.2, 0.3]], r.joint_vel, r.contact, r.force, r.ft_available)
    with pytest.raises(TrackerInputError, match="haptics.joint_pos"):
        trk.update(fr["rgb"], fr["depth"], bad, 0.0)


@pytest.mark.slow
def test_haptic_timestamps_in_the_future_are_refused(trk, episode):
    fr = episode[1][0]
    with pytest.raises(TrackerInputError, match="haptics_timestamp: .* after the frame"):
        trk.update(fr["rgb"], fr["depth"], _record(fr), 1.0, haptics_timestamp=101.0)
    with pytest.raises(TrackerInputError, match="haptics_timestamp: expected a number"):
        trk.update(fr["rgb"], fr["depth"], _record(fr), 1.0, haptics_timestamp="now")
    out = trk.update(fr["rgb"], fr["depth"], _record(fr), 1.0, haptics_timestamp=1.005)  # within 0.1 s
    assert np.all(np.isfinite(out.T_cam_obj))


@pytest.mark.parametrize(
    "pose, match",
    [
        ("eye", "T_cam_obj: expected a 4x4 pose, got str"),
        (None, r"reset\(None\): registration needs the hand-eye transform"),  # no T_cam_palm given
        ([[1, 0], [0, 1, 0]], "T_cam_obj: expected a 4x4 pose"),
        (np.diag([1.0, 1, 1, 1]), "behind the camera"),  # z = 0
    ],
)
def test_bad_reset_arguments(trk, pose, match):
    with pytest.raises(TrackerInputError, match=match):
        trk.reset(pose)


@pytest.mark.slow
def test_pose_behind_the_camera_is_refused_at_reset(trk, episode):
    fr = episode[1][0]
    T = np.array(fr["T_cam_obj"], dtype=np.float64)
    T[2, 3] = -abs(T[2, 3])
    with pytest.raises(TrackerInputError, match=r"z = -0\.\d+ m, behind the camera"):
        trk.reset(T)
    # the previous track is untouched
    out = trk.update(fr["rgb"], fr["depth"], _record(fr), 0.0)
    assert np.all(np.isfinite(out.T_cam_obj))


@pytest.mark.slow
def test_a_refused_frame_does_not_consume_its_timestamp(trk, episode):
    fr = episode[1][0]
    trk.update(fr["rgb"], fr["depth"], _record(fr), 0.0)
    n_steps = len(trk.history._steps)
    window_before = np.stack(list(trk.history._steps))
    for bad in (
        lambda: trk.update(fr["rgb"], fr["depth"] * 1000, _record(fr), 0.1),
        lambda: trk.update(fr["rgb"][:, :-1], fr["depth"], _record(fr), 0.1),
        lambda: trk.update(fr["rgb"], fr["depth"], {"joint_pos": 0}, 0.1),
        lambda: trk.update(fr["rgb"], fr["depth"], _record(fr), 0.1, haptics_timestamp=50.0),
    ):
        with pytest.raises(TrackerInputError):
            bad()
        assert trk.clock.last == 0.0
    assert len(trk.history._steps) == n_steps
    assert np.array_equal(np.stack(list(trk.history._steps)), window_before)
    out = trk.update(fr["rgb"], fr["depth"], _record(fr), 0.1)  # the corrected frame, same timestamp
    assert out.status in ("ok", "uncertain", "lost") and 0.0 <= out.score <= 1.0


def test_tracker_input_error_is_the_library_input_error():
    assert issubclass(TrackerInputError, InputError)


def test_reset_takes_a_new_hand_eye_transform(episode):
    run, frames = episode
    t = Tracker.from_run(run, K=frames[0]["K"])
    assert t.T_cam_palm is None
    T = np.eye(4)
    T[:3, 3] = (0.0, 0.05, 0.2)
    t.reset(frames[0]["T_cam_obj"], T_cam_palm=T)
    assert np.array_equal(t.T_cam_palm, T)
    t.reset(frames[0]["T_cam_obj"])  # None keeps it
    assert np.array_equal(t.T_cam_palm, T)
    with pytest.raises(TrackerInputError, match="T_cam_palm"):
        t.reset(frames[0]["T_cam_obj"], T_cam_palm=np.full((4, 4), np.nan))

import numpy as np
import pytest

from kinefuse.track.inputs import (
    HapticHistory,
    HapticRecord,
    HapticStreamWarning,
    TimestampCheck,
    TrackerInputError,
    check_depth,
    check_K,
    check_pose,
    check_rgb,
)

J = 16


def _record(q=0.1):
    ft = np.zeros(J)
    ft[3::4] = 1
    return HapticRecord(np.full(J, q), np.zeros(J), ft.copy(), np.ones((J, 3)), ft)


@pytest.mark.parametrize(
    "rgb, match",
    [
        (np.zeros((48, 64), np.uint8), "HxWx3"),
        (np.zeros((48, 64, 3), np.float32), "uint8"),
        (np.zeros((40, 64, 3), np.uint8), "camera's size"),
    ],
)
def test_bad_rgb(rgb, match):
    with pytest.raises(TrackerInputError, match=match):
        check_rgb(rgb, (48, 64))


@pytest.mark.parametrize(
    "depth, match",
    [
        (np.full((48, 64), 300, np.uint16), "millimetres"),
        (np.full((48, 64), 300.0, np.float32), "millimetres"),
        (np.full((48, 60), 0.3, np.float32), "aligned"),
        (np.where(np.eye(48, 64) > 0, np.nan, 0.3).astype(np.float32), "NaN"),
        (np.full((48, 64), -0.3, np.float32), "negative"),
    ],
)
def test_bad_depth(depth, match):
    with pytest.raises(TrackerInputError, match=match):
        check_depth(depth, (48, 64))


def test_good_frame_passes():
    assert check_rgb(np.zeros((48, 64, 3), np.uint8), (48, 64)).shape == (48, 64, 3)
    assert check_depth(np.full((48, 64), 0.3, np.float64), (48, 64)).dtype == np.float32


def test_bad_pose_and_intrinsics():
    with pytest.raises(TrackerInputError, match="4x4"):
        check_pose("T_cam_obj", np.eye(3))
    bad = np.eye(4)
    bad[0, 0] = 2
    with pytest.raises(TrackerInputError, match="orthonormal"):
        check_pose("T_cam_obj", bad)
    with pytest.raises(TrackerInputError, match="NaN"):
        check_pose("T_cam_obj", np.full((4, 4), np.nan))
    with pytest.raises(TrackerInputError, match="fx"):
        check_K(np.diag([0.0, 615.0, 1.0]))


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("joint_pos", np.zeros(15), "shape"),
        ("force", np.zeros((J, 2)), "shape"),
        ("joint_vel", np.full(J, np.inf), "NaN or Inf"),
        ("contact", np.full(J, 0.5), "0/1"),
        ("joint_pos", np.array(["a"] * J), "numbers"),
    ],
)
def test_bad_haptic_record(field, value, match):
    rec = _record().__dict__ | {field: value}
    with pytest.raises(TrackerInputError, match=f"haptics.{field}.*{match}"):
        HapticRecord(**rec).check(J)


def test_history_pads_then_slides_and_zeroes_force_without_sensor():
    hist = HapticHistory(J, tau=4)
    w = hist.push(_record(0.1))
    assert w.shape == (J, 4, 7) and np.all(w[:, :, 0] == np.float32(0.1))
    for q in (0.2, 0.3, 0.4, 0.5):
        w = hist.push(_record(q))
    assert np.allclose(w[0, :, 0], [0.2, 0.3, 0.4, 0.5])
    assert np.all(w[np.arange(J) % 4 != 3][:, :, 3:7] == 0)  # no F/T there: force and flag zero
    assert np.all(w[3::4, :, 6] == 1)


def test_stopped_stream_gives_zeros_and_warns():
    hist = HapticHistory(J, tau=4, stale_after_s=0.1)
    hist.push(_record())
    with pytest.warns(HapticStreamWarning, match="no haptic record"):
        w = hist.push(None)
    assert np.all(w[:, -1] == 0) and np.all(w[:, 0, 0] == np.float32(0.1))
    with pytest.warns(HapticStreamWarning, match="old"):
        w = hist.push(_record(), age_s=0.5)
    assert np.all(w[:, -1, 6] == 0)


def test_timestamps_must_increase():
    check = TimestampCheck()
    check(0.0), check(0.033)
    with pytest.raises(TrackerInputError, match="not after"):
        check(0.033)
    with pytest.raises(TrackerInputError, match="not finite"):
        check(float("nan"))

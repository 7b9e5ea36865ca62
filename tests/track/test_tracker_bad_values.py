"""Issue 37: inputs that passed validation and then poisoned the tracker are refused up front (a reset pose
nearer the camera than the tracker works, huge or unphysical haptic values, a principal point off the
image's centre, a hand-eye transform that puts the fingertips behind the camera), an update that fails
inside changes nothing, and a recovery without the hand needs the tool in view."""

import warnings

import numpy as np
import pytest

from kinefuse.data.dataset import episode_frames
from kinefuse.track.config import TrackerConfig
from kinefuse.track.inputs import (
    JOINT_LIMIT_MARGIN_RAD,
    MAX_FORCE_N,
    MAX_JOINT_SPEED_RAD_S,
    HapticRanges,
    HapticRecord,
    TrackerInputError,
)
from kinefuse.track.tracker import RECOVERY_MIN_VIS, Tracker


def _record(fr, **change) -> HapticRecord:
    h = fr["haptics"][:, -1]
    r = HapticRecord(h[:, 0].copy(), h[:, 1].copy(), h[:, 2].copy(), h[:, 3:6].copy(), h[:, 6].copy())
    return HapticRecord(**{**r.__dict__, **change})


def _tracker(run, frames, **kw) -> Tracker:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t = Tracker.from_run(run, K=frames[0]["K"], config=TrackerConfig(runtime="torch"), **kw)
    t.reset(frames[0]["T_cam_obj"])
    return t


@pytest.mark.slow
@pytest.mark.parametrize("z", [0.0011, 0.01, 0.04, 0.0499])
@pytest.mark.parametrize("palm", [False, True])
def test_reset_nearer_than_the_working_range_is_refused(tiny_run, episode, z, palm):
    frames, T_cam_palm = episode
    trk = _tracker(tiny_run, frames, **({"T_cam_palm": T_cam_palm} if palm else {}))
    T = np.array(frames[0]["T_cam_obj"], np.float64)
    T[2, 3] = z
    before = trk.T.copy()
    with pytest.raises(TrackerInputError, match=r"T_cam_obj: .* nearer the camera than the tracker works"):
        trk.reset(T)
    assert np.array_equal(trk.T, before)
    fr = frames[1]
    assert np.all(np.isfinite(trk.update(fr["rgb"], fr["depth"], _record(fr), 0.0).T_cam_obj))


def test_reset_far_away_or_a_palm_in_millimetres_is_refused(tiny_run, episode):
    frames, T_cam_palm = episode
    trk = _tracker(tiny_run, frames)
    T = np.array(frames[0]["T_cam_obj"], np.float64)
    T[:3, 3] *= 1000
    with pytest.raises(TrackerInputError, match=r"T_cam_obj: the tool's centre is at z = .* \(millimetres\?"):
        trk.reset(T)
    palm_mm = T_cam_palm.copy()
    palm_mm[:3, 3] *= 1000
    with pytest.raises(TrackerInputError, match="T_cam_palm: translation"):
        trk.reset(frames[0]["T_cam_obj"], T_cam_palm=palm_mm)
    assert trk.T_cam_palm is None  # a refused reset changes nothing, the hand-eye transform included


@pytest.mark.slow
def test_registration_with_the_fingertips_behind_the_camera_is_refused(tiny_run, episode):
    frames, T_cam_palm = episode
    trk = _tracker(tiny_run, frames, T_cam_palm=T_cam_palm)
    behind = T_cam_palm.copy()
    behind[2, 3] = -abs(behind[2, 3])
    trk.reset(None, T_cam_palm=behind)
    fr = frames[0]
    for _ in range(2):  # refused every time, with nothing consumed
        with pytest.raises(TrackerInputError, match="T_cam_palm: the fingertips' centroid .* not in front"):
            trk.update(fr["rgb"], fr["depth"], _record(fr), 0.0)
        assert trk.clock.last is None and trk._register_next and not trk.history._steps
    trk.reset(None, T_cam_palm=T_cam_palm)
    out = trk.update(fr["rgb"], fr["depth"], _record(fr), 0.0)
    assert out.note == "registered" and np.all(np.isfinite(out.T_cam_obj))


def test_recovery_skips_priors_nearer_than_the_working_range(tiny_run, episode):
    """A last ok pose nearer the camera than the registration's hypotheses: the recovery fails with a note
    instead of raising (the 'no hypothesis in front of the camera' ValueError)."""
    frames, _ = episode
    trk = _tracker(tiny_run, frames)
    near = np.array(frames[0]["T_cam_obj"], np.float64)
    near[2, 3] = 0.02
    trk._last_ok = near
    fr = frames[0]
    T, score, f, note = trk._register(fr["rgb"], fr["depth"], None, _record(fr), seeded=True)
    assert note.startswith("recovery failed: no prior") and score == 0.0 and np.array_equal(T, trk.T)


HUGE = [
    ("force", 1e38, r"haptics.force: 1e\+38 N at joint 3, beyond the physical bound"),
    ("force", -1e30, "haptics.force: .* beyond the physical bound"),
    ("joint_pos", 1e38, "haptics.joint_pos: joint 3 at 1e\\+38 rad, outside its limits"),
    ("joint_pos", 45.0, r"outside its limits .* \(degrees\? pass radians\)"),
    ("joint_vel", 1e38, "haptics.joint_vel: 1e\\+38 rad/s at joint 3, beyond the physical bound"),
    ("joint_vel", -1e5, "haptics.joint_vel: .* beyond the physical bound"),
]


def _bad(fr, field, value) -> HapticRecord:
    bad = np.array(getattr(_record(fr), field), np.float64)
    bad.flat[3 * (3 if field == "force" else 1)] = value  # joint 3
    return _record(fr, **{field: bad})


@pytest.mark.parametrize("field, value, match", HUGE)
def test_huge_or_unphysical_haptic_values_are_refused(episode, field, value, match):
    from kinefuse.hand import load_hand

    frames, _ = episode
    hand = load_hand()
    with pytest.raises(TrackerInputError, match=match):
        _bad(frames[1], field, value).check(hand.n_joints, HapticRanges.of(hand))


@pytest.mark.slow
def test_huge_haptic_values_leave_no_trace(tiny_run, episode):
    """Each value of HUGE sent in turn, a valid update after each: refused, and every valid update gives the
    pose and status of a twin tracker that was never sent them (nothing left in the window or the clock)."""
    frames, T_cam_palm = episode
    trk = _tracker(tiny_run, frames, T_cam_palm=T_cam_palm)
    twin = _tracker(tiny_run, frames, T_cam_palm=T_cam_palm)
    for k, (field, value, match) in enumerate(HUGE):
        fr = frames[k % len(frames)]
        if k:
            with pytest.raises(TrackerInputError, match=match):
                trk.update(fr["rgb"], fr["depth"], _bad(fr, field, value), 0.1 * k)
            assert trk.clock.last == 0.1 * (k - 1)
        a = trk.update(fr["rgb"], fr["depth"], _record(fr), 0.1 * k)
        b = twin.update(fr["rgb"], fr["depth"], _record(fr), 0.1 * k)
        assert np.array_equal(a.T_cam_obj, b.T_cam_obj) and a.status == b.status


@pytest.mark.slow
def test_a_huge_joint_angle_leaves_no_trace_with_the_shipped_checkpoint(episode):
    """The case that raised on that update and the next 3 with kinefuse-cpu."""
    frames, T_cam_palm = episode
    trk = _tracker("kinefuse-cpu", frames, T_cam_palm=T_cam_palm)
    twin = _tracker("kinefuse-cpu", frames, T_cam_palm=T_cam_palm)
    for t in (trk, twin):
        t.update(frames[0]["rgb"], frames[0]["depth"], _record(frames[0]), 0.0)
    with pytest.raises(TrackerInputError, match="haptics.joint_pos: joint 3"):
        trk.update(frames[1]["rgb"], frames[1]["depth"], _bad(frames[1], "joint_pos", 1e38), 0.1)
    for k, fr in enumerate(frames[1:5]):  # tau = 4: the window that held the value
        a = trk.update(fr["rgb"], fr["depth"], _record(fr), 0.1 * (k + 1))
        b = twin.update(fr["rgb"], fr["depth"], _record(fr), 0.1 * (k + 1))
        assert np.array_equal(a.T_cam_obj, b.T_cam_obj) and a.status == b.status


def test_haptic_ranges_are_the_hands_limits_with_a_margin():
    from kinefuse.hand import load_hand

    hand = load_hand()
    ranges = HapticRanges.of(hand)
    assert np.allclose(ranges.lower, hand.lower - JOINT_LIMIT_MARGIN_RAD)
    assert np.allclose(ranges.upper, hand.upper + JOINT_LIMIT_MARGIN_RAD)
    J = hand.n_joints
    z = np.zeros(J)
    ok = HapticRecord(
        hand.upper + 0.9 * JOINT_LIMIT_MARGIN_RAD,
        np.full(J, MAX_JOINT_SPEED_RAD_S),
        z,
        np.full((J, 3), -MAX_FORCE_N),
        z,
    )
    assert ok.check(J, ranges).joint_pos.shape == (J,)  # fmt: skip
    low = HapticRecord(hand.lower - 1.1 * JOINT_LIMIT_MARGIN_RAD, z, z, np.zeros((J, 3)), z)
    with pytest.raises(TrackerInputError, match="haptics.joint_pos: joint 0 at"):
        low.check(J, ranges)
    assert low.check(J).joint_pos.shape == (J,)  # without ranges: shapes and numbers only


@pytest.mark.parametrize(
    "K, hw, match",
    [
        (np.array([[100.0, 0, 0], [0, 100, 0], [0, 0, 1]]), (72, 96), "off the centre of the 96x72"),
        (np.array([[100.0, 0, 80], [0, 100, 60], [0, 0, 1]]), (72, 96), "off the centre"),  # K of 160x120
        (np.array([[100.0, 0, 48], [0, 100, 71], [0, 0, 1]]), (72, 96), "off the centre"),
    ],
)
def test_principal_point_off_the_centre_is_refused(tiny_run, episode, K, hw, match):
    if K[0, 2] == 0:  # zero: refused when the tracker is built, whatever the image size
        with pytest.raises(TrackerInputError, match=r"K: principal point \(cx, cy\) = \(0, 0\) is zero"):
            Tracker.from_run(tiny_run, K=K)
        return
    frames, _ = episode
    with pytest.raises(TrackerInputError, match=f"K: principal point .* {match}"):
        Tracker.from_run(tiny_run, K=K, image_hw=hw)
    trk = Tracker.from_run(tiny_run, K=K)  # the size comes with the first frame: refused there
    trk.reset(frames[0]["T_cam_obj"])
    fr = frames[0]
    with pytest.raises(
        TrackerInputError, match="K: principal point .* off the centre of the 96x72 first frame"
    ):
        trk.update(fr["rgb"], fr["depth"], _record(fr), 0.0)
    assert trk.image_hw is None and trk.clock.last is None


@pytest.mark.slow
def test_a_failure_inside_an_update_leaves_no_state_behind(tiny_run, episode, monkeypatch):
    import kinefuse.track.tracker as tracker_module

    frames, T_cam_palm = episode
    trk = _tracker(tiny_run, frames, T_cam_palm=T_cam_palm)
    fr = frames[0]
    trk.update(fr["rgb"], fr["depth"], _record(fr), 0.0)
    before = (trk.T.copy(), trk.clock.last, np.stack(list(trk.history._steps)), trk._tips.copy())

    def boom(*a, **k):
        raise RuntimeError("refinement failed")

    monkeypatch.setattr(tracker_module, "refine_step", boom)
    with pytest.raises(RuntimeError):
        trk.update(frames[1]["rgb"], frames[1]["depth"], _record(frames[1]), 0.1)
    assert np.array_equal(trk.T, before[0]) and trk.clock.last == before[1]
    assert np.array_equal(np.stack(list(trk.history._steps)), before[2]) and np.array_equal(
        trk._tips, before[3]
    )


@pytest.fixture(scope="module")
def painted(tmp_path_factory):
    """A 320x240 test episode, and its frames with the tool painted out from frame 2 on (rgb: the image's
    median colour, depth: invalid)."""
    from kinefuse.data.generate import generate

    out = tmp_path_factory.mktemp("painted") / "ds"
    generate(out, episodes=1, frames=12, test_episodes=1, width=320, height=240, seed=7, progress=False)
    frames = list(episode_frames(out / "test_00000.h5"))
    painted = []
    for i, fr in enumerate(frames):
        rgb, depth = fr["rgb"].copy(), fr["depth"].copy()
        if i >= 2:
            m = fr["mask"] > 0
            rgb[m] = np.median(rgb[~m], axis=0).astype(np.uint8)
            depth[m] = 0.0
        painted.append((rgb, depth, fr))
    return painted


@pytest.mark.slow
def test_a_tool_painted_out_of_the_image_is_not_recovered_as_ok(painted):
    """Without T_cam_palm (no hand, no recovery gate), a recovery seen on less than RECOVERY_MIN_VIS of its
    silhouette stays "unconfirmed", at most "uncertain", until an update sees the tool: on frames without the
    tool no recovered track is "ok", and no update is "ok" farther than the lost tolerance (2 cm) off."""
    fr0 = painted[0][2]
    trk = Tracker.from_run("kinefuse-cpu", K=fr0["K"])
    trk.reset(fr0["T_cam_obj"])
    recovered = False
    for i, (rgb, depth, fr) in enumerate(painted):
        out = trk.update(rgb, depth, _record(fr), i / 30)
        err_cm = np.linalg.norm(out.T_cam_obj[:3, 3] - fr["T_cam_obj"][:3, 3]) * 100
        recovered = recovered or "recovered" in out.note
        if i < 2:
            assert out.status == "ok"
        else:
            assert out.status != "ok" or (not recovered and err_cm <= 2.0), (i, out.note, out.score, err_cm)
    assert recovered  # the case: recoveries onto the empty image happen, and are not reported "ok"


@pytest.mark.slow
def test_an_unconfirmed_recovery_is_confirmed_once_the_tool_is_seen(painted):
    """The same track with the tool back in view from frame 8: its updates see the tool (vis >= 0.25) and
    report "ok" again."""
    fr0 = painted[0][2]
    trk = Tracker.from_run("kinefuse-cpu", K=fr0["K"])
    trk.reset(fr0["T_cam_obj"])
    statuses = []
    for i, (rgb, depth, fr) in enumerate(painted):
        if i >= 8:
            rgb, depth = fr["rgb"], fr["depth"]
        statuses.append(trk.update(rgb, depth, _record(fr), i / 30).status)
    assert "ok" in statuses[8:] and not trk._unconfirmed
    assert RECOVERY_MIN_VIS == 0.25

import numpy as np
import pytest

from kinefuse.data.dataset import FrameDataset, episode_frames
from kinefuse.track.config import TrackerConfig
from kinefuse.track.inputs import HapticRecord, HapticStreamWarning, TrackerInputError
from kinefuse.track.tracker import Tracker


@pytest.fixture(scope="module")
def tracker_and_frames(tiny_data, tiny_run):
    ep = FrameDataset(tiny_data, split="test").episodes[0]
    frames = list(episode_frames(ep["path"]))
    return Tracker.from_run(tiny_run, K=frames[0]["K"], image_hw=frames[0]["rgb"].shape[:2]), frames


def _record(fr):
    h = fr["haptics"][:, -1]  # J,7 newest step
    return HapticRecord(h[:, 0], h[:, 1], h[:, 2], h[:, 3:6], h[:, 6])


@pytest.mark.slow
def test_tracks_a_recorded_episode_with_finite_poses(tracker_and_frames):
    trk, frames = tracker_and_frames
    trk.reset(frames[0]["T_cam_obj"])
    for t, fr in enumerate(frames):
        out = trk.update(fr["rgb"], fr["depth"], _record(fr), timestamp=t / 30)
        assert out.T_cam_obj.shape == (4, 4) and np.all(np.isfinite(out.T_cam_obj))
        assert len(out.iterations) == 2 and out.timings_ms["total"] > 0
    shares = trk.update(frames[0]["rgb"], frames[0]["depth"], _record(frames[0]), 10.0, return_attention=True)
    assert all(abs(sum(h) - 1) < 1e-4 for h in shares.attention["rot"])


@pytest.mark.slow
def test_bad_inputs_are_refused(tracker_and_frames):
    trk, frames = tracker_and_frames
    fr = frames[0]
    trk.reset(fr["T_cam_obj"])
    trk.update(fr["rgb"], fr["depth"], _record(fr), timestamp=1.0)
    with pytest.raises(TrackerInputError, match="not after"):
        trk.update(fr["rgb"], fr["depth"], _record(fr), timestamp=0.5)
    with pytest.raises(TrackerInputError, match="millimetres"):
        trk.update(fr["rgb"], fr["depth"] * 1000, _record(fr), timestamp=2.0)
    with pytest.raises(TrackerInputError, match="rgb"):
        trk.update(fr["rgb"][:-1], fr["depth"], _record(fr), timestamp=3.0)
    with pytest.raises(TrackerInputError, match="haptics.force"):
        bad = _record(fr)
        trk.update(
            fr["rgb"],
            fr["depth"],
            HapticRecord(bad.joint_pos, bad.joint_vel, bad.contact, bad.force[:, :2], bad.ft_available),
            timestamp=4.0,
        )
    with pytest.raises(TrackerInputError, match="orthonormal"):
        trk.reset(np.diag([2.0, 1, 1, 1]))


@pytest.mark.slow
def test_update_before_reset_and_stopped_haptics(tracker_and_frames):
    trk, frames = tracker_and_frames
    fresh = Tracker(trk.model, trk.tool, K=trk.K, image_hw=trk.image_hw)
    with pytest.raises(TrackerInputError, match="reset"):
        fresh.update(frames[0]["rgb"], frames[0]["depth"], None, 0.0)
    fresh.reset(frames[0]["T_cam_obj"])
    with pytest.warns(HapticStreamWarning):
        out = fresh.update(frames[0]["rgb"], frames[0]["depth"], None, 0.0)
    assert np.all(np.isfinite(out.T_cam_obj))


@pytest.mark.slow
def test_onnx_runtime_tracks_as_pytorch_does(tiny_data, tiny_run):
    from kinefuse.models.runtime import OnnxModule, onnx_available

    if not onnx_available():
        pytest.skip("onnx / onnxruntime not installed")
    ep = FrameDataset(tiny_data, split="test").episodes[0]
    frames = list(episode_frames(ep["path"]))[:8]
    kw = {"K": frames[0]["K"], "image_hw": frames[0]["rgb"].shape[:2]}
    fast, ref = (
        Tracker.from_run(tiny_run, **kw),
        Tracker.from_run(tiny_run, config=TrackerConfig(runtime="torch"), **kw),
    )
    assert fast.runtime == "onnx" and isinstance(fast.model.visual, OnnxModule)  # the default on the CPU
    assert ref.runtime == "torch" and not any(isinstance(m, OnnxModule) for m in ref.model.modules())
    exact = Tracker.from_run(tiny_run, config=TrackerConfig(fold_batchnorm=False), **kw)
    assert exact.runtime == "torch"  # the exact copy `kinefuse evaluate` tracks with stays in PyTorch
    for trk in (fast, ref):
        trk.reset(frames[0]["T_cam_obj"])
    for t, fr in enumerate(frames):
        a, b = (trk.update(fr["rgb"], fr["depth"], _record(fr), timestamp=t / 30) for trk in (fast, ref))
        np.testing.assert_allclose(a.T_cam_obj, b.T_cam_obj, atol=1e-5)
        assert a.status == b.status and abs(a.score - b.score) < 1e-3


def test_runtime_is_checked(tracker_and_frames):
    trk, _ = tracker_and_frames
    with pytest.raises(TrackerInputError, match="runtime: expected"):
        Tracker(trk.model, trk.tool, K=trk.K, config=TrackerConfig(runtime="tensorrt"))
    with pytest.raises(TrackerInputError, match="runtime 'onnx'"):
        Tracker(trk.model, trk.tool, K=trk.K, config=TrackerConfig(runtime="onnx", bf16=True))
    assert Tracker(trk.model, trk.tool, K=trk.K, config=TrackerConfig(bf16=True)).runtime == "torch"

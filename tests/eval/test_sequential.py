import numpy as np
import pytest

from kinefuse.data.augment import occluded_frames
from kinefuse.eval.sequential import track_sequence

PTS = np.random.default_rng(0).uniform(-0.05, 0.05, (200, 3))


def _episode(T=30):
    frames = []
    for t in range(T):
        T_gt = np.eye(4)
        T_gt[:3, 3] = [0.001 * t, 0.0, 0.3]
        rgb = np.full((60, 80, 3), 128, np.uint8)
        depth = np.full((60, 80), 0.3, np.float32)
        mask = np.zeros((60, 80), np.uint8)
        mask[20:40, 30:50] = 1
        frames.append({"T_cam_obj": T_gt, "rgb": rgb, "depth": depth, "mask": mask})
    return frames


def test_oracle_refiner_has_zero_error():
    frames = _episode()
    res = track_sequence(lambda f, T_hyp: f["T_cam_obj"], frames, PTS)
    assert np.all(res.pos_cm == 0) and np.all(res.ang_deg < 1e-5) and np.all(res.add_cm == 0)
    assert res.diverged_at is None


def test_biased_refiner_accumulates_error_and_diverges():
    def biased(frame, T_hyp):  # ignores the observation and adds 3 mm of drift per frame
        T = T_hyp.copy()
        T[0, 3] += 0.003
        return T

    res = track_sequence(biased, _episode(40), PTS)
    assert np.all(np.diff(res.pos_cm[1:]) > 0)  # error grows step after step
    assert res.diverged_at is not None and 10 < res.diverged_at < 40


def test_hypothesis_is_previous_estimate():
    seen = []

    def spy(frame, T_hyp):
        seen.append(T_hyp.copy())
        T = T_hyp.copy()
        T[1, 3] += 0.01
        return T

    frames = _episode(5)
    res = track_sequence(spy, frames, PTS)
    assert np.allclose(seen[0], frames[0]["T_cam_obj"])
    for t in range(1, 5):
        assert np.allclose(seen[t], res.T_est[t - 1])


def test_nan_pose_from_step_is_refused():
    with pytest.raises(ValueError, match="invalid pose"):
        track_sequence(lambda f, T: np.full((4, 4), np.nan), _episode(3), PTS)


def test_occlusion_masks_identical_across_models_and_hit_the_object():
    a = [f["depth"] for f in occluded_frames(_episode(10), 0.5, seed=1, episode=2)]
    b = [f["depth"] for f in occluded_frames(_episode(10), 0.5, seed=1, episode=2)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    for d in a:
        blank = d == 0
        assert 0.4 * 400 <= blank[20:40, 30:50].sum() <= 0.6 * 400 and not blank[:20].any()
    clean = [f["depth"] for f in occluded_frames(_episode(3), 0.0, seed=1, episode=2)]
    assert all(np.all(d > 0) for d in clean)


def test_a_step_that_diverges_behind_the_camera_or_jumps_keeps_the_previous_estimate():
    from types import SimpleNamespace

    from kinefuse.eval.evaluate import _step_fn
    from kinefuse.models.crops import renderable

    T_hyp = np.eye(4)
    T_hyp[2, 3] = 0.3
    behind = T_hyp.copy()
    behind[2, 3] = -0.05
    model = SimpleNamespace(uses_haptics=False, refine=lambda *a, **k: [T_hyp.copy(), behind])
    step = _step_fn(model, tool=None)
    assert not renderable(behind) and renderable(T_hyp)
    assert np.array_equal(step({"rgb": None, "depth": None, "K": None}, T_hyp), T_hyp)
    ok = T_hyp.copy()
    ok[0, 3] = 0.01
    model.refine = lambda *a, **k: [ok]
    assert np.array_equal(step({"rgb": None, "depth": None, "K": None}, T_hyp), ok)
    jump = T_hyp.copy()
    jump[0, 3] = 0.06  # more than the Tracker's 5 cm per frame: refused as it is by the Tracker
    model.refine = lambda *a, **k: [jump]
    assert np.array_equal(step({"rgb": None, "depth": None, "K": None}, T_hyp), T_hyp)

import numpy as np
import pytest

from kinefuse.data.augment import (
    ForceAugment,
    eval_occlusion_rng,
    object_box,
    occlude_frame,
    occlusion_rect,
    rgbd_noise,
)
from kinefuse.haptic_layout import CH_FT_AVAILABLE


def _frame(h=120, w=160):
    rgb = np.full((h, w, 3), 200, np.uint8)
    depth = np.full((h, w), 0.5, np.float32)
    mask = np.zeros((h, w), np.uint8)
    mask[40:80, 50:110] = 1
    return rgb, depth, mask


@pytest.mark.parametrize("ratio", [0.1, 0.3, 0.5, 0.7, 0.9])
def test_occlusion_covers_ratio_of_object_box(ratio):
    rgb, depth, mask = _frame()
    box = object_box(mask)
    areas = []
    for k in range(20):
        u0, v0, u1, v1 = occlusion_rect(box, ratio, np.random.default_rng(k), rgb.shape[:2])
        assert box[0] <= u0 < u1 <= box[2] and box[1] <= v0 < v1 <= box[3]
        areas.append((u1 - u0) * (v1 - v0) / (40 * 60))
    assert abs(np.mean(areas) - ratio) < 0.05


def test_eval_masks_identical_for_every_caller_and_differ_across_frames():
    rgb, depth, mask = _frame()
    a = occlude_frame(rgb, depth, mask, 0.5, eval_occlusion_rng(0, 3, 7, 0.5))
    b = occlude_frame(rgb, depth, mask, 0.5, eval_occlusion_rng(0, 3, 7, 0.5))
    c = occlude_frame(rgb, depth, mask, 0.5, eval_occlusion_rng(0, 3, 8, 0.5))
    assert a[2] == b[2] and np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert a[2] != c[2]
    u0, v0, u1, v1 = a[2]
    assert np.all(a[1][v0:v1, u0:u1] == 0) and np.all(depth == 0.5)  # input untouched


def test_zero_ratio_and_invisible_object_leave_frame_unchanged():
    rgb, depth, mask = _frame()
    assert occlude_frame(rgb, depth, mask, 0.0, np.random.default_rng(0))[2] is None
    assert occlude_frame(rgb, depth, np.zeros_like(mask), 0.5, np.random.default_rng(0))[2] is None


def test_force_augment_respects_availability_and_dropout():
    h = np.zeros((16, 4, 7), np.float32)
    h[3::4, :, 3:6] = 1.0
    h[3::4, :, CH_FT_AVAILABLE] = 1.0
    out = ForceAugment(dropout=0.0)(h, np.random.default_rng(0))
    assert np.all(out[np.arange(16) % 4 != 3][..., 3:7] == 0)  # joints without F/T stay zero
    assert not np.allclose(out[3::4, :, 3:6], 1.0)
    dropped = ForceAugment(dropout=1.0)(h, np.random.default_rng(0))
    assert np.all(dropped[..., 3:7] == 0)
    same = ForceAugment()(h, np.random.default_rng(5)), ForceAugment()(h, np.random.default_rng(5))
    assert np.array_equal(*same)


def test_rgbd_noise_keeps_invalid_depth_invalid():
    rgb, depth, _ = _frame()
    depth[:10] = 0
    n_rgb, n_depth = rgbd_noise(rgb, depth, np.random.default_rng(0))
    assert n_rgb.dtype == np.uint8 and np.all(n_depth[:10] == 0) and np.all(n_depth[10:] > 0)
    assert not np.array_equal(n_rgb, rgb)

"""Pose sources: ground truth, ground truth plus a fixed-size error, a tracker; spec parsing."""

import math

import numpy as np
import pytest
import torch

from kinefuse.control.env import ToolTipReorientEnv
from kinefuse.control.pose_sources import GroundTruth, Noisy, TrackerSource, make_pose_source
from kinefuse.errors import InputError


def _axis_angle_deg(R):
    return math.degrees(math.acos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


def test_specs_parse_to_sources():
    assert isinstance(make_pose_source("gt"), GroundTruth)
    n = make_pose_source("noise:1.5,10")
    assert isinstance(n, Noisy) and (n.cm, n.deg) == (1.5, 10.0)


@pytest.mark.parametrize(
    "spec", ["", "gt:1", "noise:1", "noise:a,b", "noise:-1,2", "tracker:", "foo", "tracker:no-such-ckpt"]
)
def test_bad_specs_are_refused_with_the_spec_named(spec):
    with pytest.raises(InputError):
        make_pose_source(spec)


def test_occlusion_out_of_range_is_refused():
    with pytest.raises(InputError, match="occlusion"):
        make_pose_source("gt", 1.0)


def test_ground_truth_observes_the_true_pose():
    env = ToolTipReorientEnv("gt", max_steps=5)
    env.reset(seed=0)
    env.step(np.zeros(16))
    assert np.allclose(env._T_est, env.T_palm_tool())
    env.close()


def test_noise_source_has_exactly_the_requested_error():
    env = ToolTipReorientEnv("noise:2,10", max_steps=40)
    env.reset(seed=0)
    for _ in range(35):  # spans a redraw (every 30 steps)
        env.step(np.zeros(16))
        T, T_true = env._T_est, env.T_palm_tool()
        assert np.linalg.norm(T[:3, 3] - T_true[:3, 3]) == pytest.approx(0.02, abs=1e-9)
        assert _axis_angle_deg(T[:3, :3] @ T_true[:3, :3].T) == pytest.approx(10.0, abs=1e-6)
    env.close()


def test_only_the_pose_part_of_the_observation_depends_on_the_source():
    a = ToolTipReorientEnv("gt", max_steps=5)
    b = ToolTipReorientEnv("noise:3,30", max_steps=5)
    oa, _ = a.reset(seed=4)
    ob, _ = b.reset(seed=4)
    J, F = 16, a.hand.n_fingers
    assert np.array_equal(oa[: 3 * J + F], ob[: 3 * J + F])  # proprioception and contact
    assert not np.allclose(oa[3 * J + F :], ob[3 * J + F :])
    a.close()
    b.close()


@pytest.mark.slow
def test_tracker_source_starts_at_the_true_pose_and_tracks(tiny_run):
    env = ToolTipReorientEnv(TrackerSource(str(tiny_run)), max_steps=3, image_size=(96, 72))
    obs, info = env.reset(seed=1)
    assert info["pose_error_m"] == pytest.approx(0.0, abs=0.05)  # one refinement from the true pose
    for _ in range(3):
        obs, *_, info = env.step(np.zeros(16))
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(env._T_est))
    assert env.pose_source._t == 4  # one tracker update per control step after the first frame
    assert env.pose_source._tracker.recovery  # "tracker:" re-registers when lost, the Tracker's default
    # it knows the episode's hand-eye transform: the hand's checks of the status and recovery's priors
    assert np.allclose(env.pose_source._tracker.T_cam_palm, env.T_cam_palm())
    env.close()
    opened = make_pose_source(f"tracker-open:{tiny_run}", 0.3)  # the paper's open-loop protocol (Table II)
    env = ToolTipReorientEnv(opened, max_steps=1, image_size=(96, 72))
    env.reset(seed=1)
    assert (
        opened.spec.startswith("tracker-open:") and not opened._tracker.recovery and opened.occlusion == 0.3
    )
    env.close()


@pytest.mark.slow
def test_closing_the_scene_renderer_leaves_the_trackers_renderer_working():
    """The env frees its scene renderer (every reset, and on close) while the tracker's cached hypothesis
    renderer lives on: freeing one GL context's resources must not free the other's."""
    from kinefuse.models.crops import make_crops
    from kinefuse.objects import get_tool

    tool = get_tool("pencil")
    K = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
    T = np.eye(4)
    T[2, 3] = 0.3
    blank = (np.zeros((480, 640, 3), np.uint8), np.zeros((480, 640), np.float32))
    before = make_crops(*blank, K, T, tool, 64)[0]
    env = ToolTipReorientEnv("tracker:kinefuse-cpu", max_steps=2, image_size=(160, 120))
    env.reset(seed=0)
    env.step(np.zeros(16))
    env.close()
    after = make_crops(*blank, K, T, tool, 64)[0]
    assert before.abs().sum() > 0 and torch.equal(before, after)


@pytest.mark.slow
def test_noise_range_draws_one_size_per_episode_within_the_range():
    from kinefuse.control.pose_sources import NoisyRange

    src = NoisyRange(2.0, 20.0)
    env = ToolTipReorientEnv(src, max_steps=40)
    sizes = set()
    for seed in range(4):
        env.reset(seed=seed)
        assert 0.0 <= src.cm <= 2.0 and 0.0 <= src.deg <= 20.0
        for _ in range(3):
            env.step(np.zeros(16))
            T, T_true = env._T_est, env.T_palm_tool()
            assert np.linalg.norm(T[:3, 3] - T_true[:3, 3]) == pytest.approx(0.01 * src.cm, abs=1e-9)
        sizes.add((round(src.cm, 6), round(src.deg, 6)))
    assert len(sizes) == 4
    assert make_pose_source("noise-range:2,20").spec == "noise-range:2,20"
    env.close()


def test_a_tracker_of_another_tool_is_refused(tiny_run):
    env = ToolTipReorientEnv(TrackerSource(str(tiny_run)), tool="marker", max_steps=2, image_size=(96, 72))
    with pytest.raises(InputError, match="tool 'marker' is not the tool"):
        env.reset(seed=0)
    env.close()

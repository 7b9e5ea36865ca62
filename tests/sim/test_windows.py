"""occluders="windows": the seeded schedule of the hidden windows, and a short episode in which the moving
occluder hides the tool exactly then, touches nothing, and leaves the rest of the scene as the clean one."""

import json

import numpy as np
import pytest

from kinefuse import schema as S
from kinefuse.data.stats import hidden_windows
from kinefuse.sim import EpisodeConfig, simulate_episode
from kinefuse.sim import occluders as O


@pytest.mark.parametrize("frames", [200, 300, 120])
def test_schedule_keeps_the_start_the_gaps_and_the_lengths(frames):
    counts = set()
    for seed in range(40):
        ws = O.window_schedule(np.random.default_rng(seed), frames, 30.0)
        assert ws == O.window_schedule(np.random.default_rng(seed), frames, 30.0)  # seeded
        assert 1 <= len(ws) <= 2
        counts.add(len(ws))
        assert ws[0]["enter"] >= 20  # the tracker sees the tool first
        for w in ws:
            assert w["cover"] - w["enter"] == 9 and w["exit"] - w["uncover"] == 9  # 0.3 s slides
            assert 30 <= w["uncover"] - w["cover"] <= 51  # 1.0-1.7 s on the ray
        for a, b in zip(ws, ws[1:], strict=False):
            assert b["enter"] - a["exit"] >= 20
        assert frames - ws[-1]["exit"] >= 20  # frames left after the last window to re-acquire on
    assert counts == ({1, 2} if frames >= 200 else {1})


def test_schedule_of_a_short_episode():
    assert O.window_schedule(np.random.default_rng(0), 60, 30.0) == []  # too short for a 1 s hold
    ws = O.window_schedule(np.random.default_rng(0), 88, 30.0)  # exactly one 30-frame hold fits
    assert len(ws) == 1 and ws[0]["uncover"] - ws[0]["cover"] == 30


def window_rng(seed: int) -> np.random.Generator:
    """The moving occluder's generator of an episode seed (`simulate_episode`'s fifth stream): its first draws
    are the schedule."""
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(5)[4])


@pytest.fixture(scope="module")
def windowed():
    """100 frames (guided motion, 160x120, clean depth) with one window, and the clean episode of the seed."""
    cfg = dict(frames=100, render_scale=0.25, depth_noise=False)
    seed = next(s for s in range(50) if O.window_schedule(window_rng(s), 100, 30.0))
    arrays, attrs = simulate_episode(EpisodeConfig(occluders="windows", **cfg), seed)
    clean, clean_attrs = simulate_episode(EpisodeConfig(occluders="none", **cfg), seed)
    return arrays, attrs, clean, clean_attrs


def test_the_occluder_hides_the_tool_in_its_window(windowed):
    arrays, attrs, _, _ = windowed
    moving = [o for o in attrs[S.ATTR_OCCLUDERS] if o.get("moving") == "windows"]
    assert len(attrs[S.ATTR_OCCLUDERS]) == 1 and len(moving) == 1  # no static occluder
    json.dumps(attrs)
    occ = moving[0]
    assert occ["kind"] == "box" and len(occ["size_m"]) == 3 and occ["slide_frames"] == 9
    assert 0.45 <= occ["depth_fraction"] <= 0.75
    vis = arrays[S.VISIBLE_FRACTION]
    found = hidden_windows(vis)
    assert len(found) == len(occ["windows"]) >= 1
    for w, (a, b) in zip(occ["windows"], found, strict=True):
        assert np.all(vis[w["cover"] : w["uncover"]] < 0.05)  # on the ray: the tool is hidden
        assert w["enter"] < a <= w["cover"] and w["uncover"] <= b < w["exit"]
        assert 30 <= b - a <= 60
    first = occ["windows"][0]["enter"]
    assert np.all(vis[:first] > 0.5) and np.all(vis[occ["windows"][-1]["exit"] :] > 0.5)


def test_the_occluder_touches_nothing_and_the_rest_is_the_clean_scene(windowed):
    arrays, attrs, clean, clean_attrs = windowed
    for key in (S.T_CAM_OBJ, S.JOINT_POS, S.CONTACT, S.FORCE, S.PENETRATION_M):
        assert np.array_equal(arrays[key], clean[key]), key  # visual only: the physics is the clean one's
    rand = {k: v for k, v in attrs["randomisation"].items() if k != "occluders"}
    assert rand == {k: v for k, v in clean_attrs["randomisation"].items() if k != "occluders"}
    outside = np.ones(len(clean[S.RGB]), bool)
    occ = attrs[S.ATTR_OCCLUDERS][0]
    for w in occ["windows"]:
        outside[w["enter"] : w["exit"]] = False
    assert np.array_equal(arrays[S.RGB][outside], clean[S.RGB][outside])  # parked out of view


def test_bad_occluder_modes_are_refused():
    from kinefuse.errors import InputError

    with pytest.raises(InputError, match="windows"):
        EpisodeConfig(occluders="moving")

"""Motion source "held": the fingers alone hold the tool from frame 0 (no wrench, no gravity compensation),
at least two fingertips on the tool itself, no drop; a short tiny-render episode."""

import json

import numpy as np
import pytest

import kinefuse.sim.episode as episode
from kinefuse import schema as S
from kinefuse.data.stats import _Acc
from kinefuse.sim import EpisodeConfig, simulate_episode
from kinefuse.sim.motions import HELD_SETTLE_S, HeldMotion


@pytest.fixture(scope="module")
def held_episode():
    """30 frames (1 s) of the marker (the tool the first held grasp let fall), with every step's external
    wrench and gravity compensation on the tool recorded from frame 0 on."""
    seen = {"wrench": [], "gravcomp": [], "motion": None}
    make_motion = episode.make_motion

    def spy(name, scene, duration_s):
        motion = make_motion(name, scene, duration_s)
        step = motion.step

        def step_and_record(model, data, t):
            step(model, data, t)
            if t >= 0.0:
                seen["wrench"].append(np.abs(data.xfrc_applied[scene.tool_body]).max())
                seen["gravcomp"].append(float(model.body_gravcomp[scene.tool_body]))

        motion.step = step_and_record
        seen["motion"] = motion
        return motion

    episode.make_motion = spy
    try:
        cfg = EpisodeConfig(tool="marker", frames=30, motion="held", render_scale=0.1, depth_noise=False)
        arrays, attrs = simulate_episode(cfg, 0)
    finally:
        episode.make_motion = make_motion
    return arrays, attrs, seen


@pytest.mark.slow
def test_fingers_alone_hold_the_tool(held_episode):
    arrays, attrs, seen = held_episode
    assert isinstance(seen["motion"], HeldMotion)
    assert attrs["dropped"] == 0 and attrs["frames"] == 30
    assert len(seen["wrench"]) >= 29 * 10  # every physics step after frame 0 was seen
    assert max(seen["wrench"]) == 0.0 and max(seen["gravcomp"]) == 0.0  # no wrench, full weight
    mo = attrs["motion"]
    assert mo["name"] == "held" and mo["tool_gravcomp"] == 0.0 and mo["external_wrench_N"] == 0.0
    assert mo["handover_s"] == HELD_SETTLE_S and mo["handover_guide_force_max_N"] <= 2.0
    tips = np.asarray(mo["tool_fingertips"])
    assert tips.shape == (30,) and np.mean(tips >= 2) >= 0.8  # thumb and index on the tool itself
    assert mo["tool_fingertips_share"]["2+"] == pytest.approx(np.mean(tips >= 2), abs=1e-6)
    assert mo["fingers"]["thumb"] != mo["fingers"]["pinch"]
    assert abs(mo["pinch_axial_m"] - mo["tool_com_axial_m"]) <= 0.02  # the pinch is near the centre of mass
    assert arrays["penetration_m"].max() < 0.002
    p = arrays["T_cam_obj"][:, :3, 3]
    assert np.linalg.norm(p - p[0], axis=1).max() < 0.03  # carried, not falling


@pytest.mark.slow
def test_stats_report_the_motions_own_support(held_episode):
    """`kinefuse data stats` takes the held motion's figures (0 weight carried, no wrench, fingertips on the
    tool itself), not the scene's randomised gravity compensation, which the motion turns off."""
    arrays, attrs, _ = held_episode
    sim = {"motion": attrs["motion"], "randomisation": {"tool_gravcomp": 0.86}}
    acc = _Acc()
    ep = {S.ATTR_DROPPED: 0, S.ATTR_OBJECT_NAME: "marker", S.ATTR_OCCLUDERS: "[]"}
    ep[S.ATTR_SIM_ATTRS] = json.dumps(sim)
    acc.add(ep, arrays)
    sup = acc.result()["tool_support"]
    assert sup["motions"] == {"held": 1} and sup["weight_compensated"]["max"] == 0.0
    assert sup["guide_force_max_N"] is None and sup["motion_external_force_max_N"] == 0.0
    assert sup["motion_handover"]["handover_guide_force_max_N"] == 2.0
    assert sup["tool_fingertips_share"]["2+"] == pytest.approx(attrs["motion"]["tool_fingertips_share"]["2+"])

"""The reorientation environment: gymnasium's checker, the success logic, seeded resets, the grasp model."""

import gymnasium as gym
import numpy as np
import pytest

from kinefuse.control import env as E
from kinefuse.control.env import ToolTipReorientEnv, is_success, register


@pytest.fixture(scope="module")
def env():
    e = ToolTipReorientEnv("gt", max_steps=20)
    yield e
    e.close()


@pytest.mark.slow
def test_gymnasium_env_checker_passes():
    from gymnasium.utils.env_checker import check_env

    e = ToolTipReorientEnv("gt", max_steps=10)
    check_env(e, skip_render_check=True)
    e.close()


def test_registered_id_makes_the_env():
    register()
    e = gym.make("kinefuse/ToolTipReorient-v0", max_steps=5)
    obs, info = e.reset(seed=1)
    assert e.observation_space.contains(obs)
    assert info["successes"] == 0
    e.close()


@pytest.mark.parametrize(
    "tip_m, ang_deg, ok",
    [(0.0, 0.0, True), (0.0199, 14.9, True), (0.0201, 1.0, False), (0.001, 15.1, False), (0.05, 40.0, False)],
)
def test_success_needs_both_the_tip_and_the_axis(tip_m, ang_deg, ok):
    assert is_success(tip_m, ang_deg) is ok


@pytest.mark.slow
def test_reset_with_a_seed_is_deterministic(env):
    o1, i1 = env.reset(seed=7)
    t1 = (env.target_tip.copy(), env.target_axis.copy())
    a = np.random.default_rng(0).uniform(-1, 1, size=(5, 16))
    traj1 = [env.step(x)[0] for x in a]
    o2, _ = env.reset(seed=7)
    assert np.array_equal(o1, o2)
    assert np.array_equal(t1[0], env.target_tip) and np.array_equal(t1[1], env.target_axis)
    traj2 = [env.step(x)[0] for x in a]
    assert all(np.array_equal(p, q) for p, q in zip(traj1, traj2, strict=True))
    o3, _ = env.reset(seed=8)
    assert not np.array_equal(o1, o3)


@pytest.mark.slow
def test_episode_starts_held_with_a_target_that_is_not_yet_reached(env):
    for seed in range(3):
        env.reset(seed=seed)
        dtip, dang = env.errors()
        assert env._fingers_holding(env.data) >= E.GRASP_MIN_FINGERS
        assert not is_success(dtip, dang)
        assert dtip >= E.TARGET_MIN_TIP_M or dang >= E.TARGET_MIN_ANGLE_DEG


def test_reaching_the_target_counts_a_success_and_draws_a_new_target(env):
    env.reset(seed=3)
    tip, axis = env.tip_and_axis(env.T_palm_tool())
    env.target_tip, env.target_axis = tip.copy(), axis.copy()  # the tool is at its target now
    _, reward, terminated, _, info = env.step(np.zeros(16))
    assert info["is_success"] and info["successes"] == 1
    assert reward > E.SUCCESS_BONUS / 2
    assert not terminated
    assert not is_success(*env.errors())  # a new target, away from the tool
    _, _, _, _, info = env.step(np.zeros(16))
    assert info["successes"] == 1 and not info["is_success"]


@pytest.mark.slow
def test_episode_is_truncated_after_max_steps():
    e = ToolTipReorientEnv("gt", max_steps=4)
    e.reset(seed=0)
    flags = [e.step(np.zeros(16))[3] for _ in range(4)]
    assert flags == [False, False, False, True]
    e.close()


@pytest.mark.slow
def test_fingers_that_open_lose_the_tool():
    e = ToolTipReorientEnv("gt", max_steps=300)
    e.reset(seed=2)
    open_dir = -np.ones(16)  # every joint toward its lower limit: the hand opens
    terminated, info = False, {}
    for _ in range(200):
        _, reward, terminated, truncated, info = e.step(open_dir)
        assert info["lost"] == terminated  # what the training curve's lost_share counts
        if terminated:
            break
    assert terminated and reward < -E.DROP_PENALTY / 2
    e.close()


def test_bad_actions_are_refused(env):
    from kinefuse.errors import InputError

    env.reset(seed=0)
    with pytest.raises(InputError, match="action"):
        env.step(np.zeros(3))
    with pytest.raises(InputError, match="action"):
        env.step(np.full(16, np.nan))


@pytest.mark.slow
def test_targets_are_reached_by_the_finger_posture_they_were_drawn_with():
    """The kinematic draw's `target_q` carries the tool to the target: a controller that only moves the joint
    targets to it (an oracle, no pose feedback) reaches targets, and none is an instant success."""
    e = ToolTipReorientEnv("gt", max_steps=120)
    reached = 0
    for seed in (1, 2):
        e.reset(seed=seed)
        sc = e.scene
        for _ in range(120):
            step = np.clip((e.target_q - e.data.ctrl[sc.actuator_ids]) / E.ACTION_SCALE_RAD, -1, 1)
            before = e.errors()
            assert not is_success(*before)  # every drawn target starts away from the tool
            _, _, terminated, truncated, info = e.step(step)
            if terminated or truncated:
                break
        reached += info["successes"]
    assert reached >= 3
    e.close()


def test_target_draw_is_kinematic_and_far_enough(env):
    env.reset(seed=5)
    q, t = env.data.qpos.copy(), env.data.time
    for _ in range(10):
        env._draw_target()
        dtip, dang = env.errors()
        assert dtip >= E.TARGET_MIN_TIP_M or dang >= E.TARGET_MIN_ANGLE_DEG
    assert np.array_equal(env.data.qpos, q) and env.data.time == t  # no physics was stepped to draw


@pytest.mark.slow
def test_privileged_observation_appends_the_true_pose_block():
    a = ToolTipReorientEnv("noise:3,30", max_steps=5, privileged=True)
    o, _ = a.reset(seed=4)
    n = a.n_actor_obs
    assert o.shape == (n + E.N_POSE_OBS,) and a.observation_space.contains(o)
    g = ToolTipReorientEnv("gt", max_steps=5)
    og, _ = g.reset(seed=4)
    assert og.shape == (n,)
    assert np.array_equal(o[n:], og[n - E.N_POSE_OBS :])  # the appended block is the true pose's
    assert not np.allclose(o[n - E.N_POSE_OBS : n], og[n - E.N_POSE_OBS :])  # the actor's block is noisy
    a.close()
    g.close()


@pytest.mark.slow
def test_two_fingers_holding_costs_reward():
    e = ToolTipReorientEnv("gt", max_steps=5)
    e.reset(seed=0)
    e._fingers_holding = lambda data: E.GRASP_MIN_FINGERS  # as if only two fingertips held on
    _, r_two, *_ = e.step(np.zeros(16))
    e.close()
    f = ToolTipReorientEnv("gt", max_steps=5)
    f.reset(seed=0)
    f._fingers_holding = lambda data: 4
    _, r_four, *_ = f.step(np.zeros(16))
    f.close()
    assert r_four - r_two == pytest.approx(E.GRASP_WARN_PENALTY, abs=1e-6)


@pytest.mark.slow
def test_a_target_not_reached_in_time_is_replaced_without_a_success():
    e = ToolTipReorientEnv("gt", max_steps=E.TARGET_TIMEOUT_STEPS + 5)
    e.reset(seed=0)
    first = e.target_tip.copy()
    for _ in range(E.TARGET_TIMEOUT_STEPS):
        _, _, terminated, _, info = e.step(np.zeros(16))  # the hand holds still: the target is never reached
        assert not terminated
    assert info["successes"] == 0 and info["target_timeouts"] == 1
    assert not np.array_equal(first, e.target_tip)
    e.close()

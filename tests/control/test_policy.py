"""PPO training smoke run, pickle-free save/load, evaluation with paired seeds, the CLI."""

import json

import numpy as np
import pytest

from kinefuse.cli.main import main
from kinefuse.control.evaluate import evaluate_source, plot_tolerance, tolerance_grid
from kinefuse.control.policy import PPOConfig, load_policy, train_policy


@pytest.fixture(scope="module")
def tiny_policy(tmp_path_factory):
    out = tmp_path_factory.mktemp("policy") / "p"
    cfg = PPOConfig(timesteps=128, n_envs=1, n_steps=64, batch_size=32, n_epochs=1, net_arch=[16])
    meta = train_policy(out, cfg, log=lambda *a: None)
    return out, meta


@pytest.mark.slow
def test_training_writes_a_loadable_policy_and_its_curve(tiny_policy):
    out, meta = tiny_policy
    assert meta["steps"] >= 128 and meta["obs_dim"] > 0
    for name in ("policy.safetensors", "policy.json", "curve.jsonl", "train_state/state.json"):
        assert (out / name).is_file(), name
    policy, meta2 = load_policy(out)
    assert meta2["steps"] == meta["steps"]
    obs = np.zeros(meta["obs_dim"], np.float32)
    a1, _ = policy.predict(obs, deterministic=True)
    a2, _ = load_policy(out)[0].predict(obs, deterministic=True)
    assert a1.shape == (16,) and np.array_equal(a1, a2)


@pytest.mark.slow
def test_training_refuses_to_overwrite_and_resumes(tiny_policy, tmp_path):
    from kinefuse.errors import InputError

    out, meta = tiny_policy
    cfg = PPOConfig(timesteps=128, n_envs=1, n_steps=64, batch_size=32, n_epochs=1, net_arch=[16])
    with pytest.raises(InputError, match="already"):
        train_policy(out, cfg, log=lambda *a: None)
    more = PPOConfig(timesteps=192, n_envs=1, n_steps=64, batch_size=32, n_epochs=1, net_arch=[16])
    m2 = train_policy(out, more, resume=True, log=lambda *a: None)
    assert m2["steps"] >= 192


@pytest.mark.slow
def test_same_seed_same_policy(tmp_path):
    cfg = PPOConfig(timesteps=64, n_envs=1, n_steps=32, batch_size=32, n_epochs=1, net_arch=[8], seed=3)
    train_policy(tmp_path / "a", cfg, log=lambda *a: None)
    train_policy(tmp_path / "b", cfg, log=lambda *a: None)
    sa = (tmp_path / "a" / "policy.safetensors").read_bytes()
    sb = (tmp_path / "b" / "policy.safetensors").read_bytes()
    assert sa == sb


@pytest.mark.slow
def test_evaluation_is_paired_and_summarised_over_seeds(tiny_policy):
    policy, _ = load_policy(tiny_policy[0])
    r1 = evaluate_source(policy, "gt", episodes=2, seeds=2, max_steps=6, progress=False)
    r2 = evaluate_source(policy, "gt", episodes=2, seeds=2, max_steps=6, progress=False)
    assert r1["per_seed"] == r2["per_seed"] and len(r1["per_seed"]) == 2
    assert r1["successes_mean"] == pytest.approx(np.mean(r1["per_seed"]))
    assert r1["successes_std"] == pytest.approx(np.std(r1["per_seed"]))
    assert r1["pose_error_cm"] == 0.0
    rn = evaluate_source(policy, "noise:1,5", episodes=2, seeds=2, max_steps=6, progress=False)
    assert rn["pose_error_cm"] == pytest.approx(1.0, abs=1e-6)


@pytest.mark.slow
def test_tolerance_grid_and_plot(tiny_policy, tmp_path):
    policy, _ = load_policy(tiny_policy[0])
    tol = tolerance_grid(policy, cms=(0.0, 2.0), degs=(0.0, 20.0), episodes=1, max_steps=4, progress=False)
    assert np.array(tol["successes"]).shape == (2, 2)
    png = plot_tolerance(tol, tmp_path / "tol.png", {"V-only": (3.0, 40.0)})
    assert png.stat().st_size > 1000


@pytest.mark.slow
def test_cli_evaluate_json(tiny_policy, capsys):
    rc = main(
        [
            "manip",
            "evaluate",
            "--policy",
            str(tiny_policy[0]),
            "--pose-source",
            "gt",
            "--episodes",
            "1",
            "--seeds",
            "1",
            "--max-steps",
            "4",
            "--json",
        ]
    )
    assert rc == 0
    r = json.loads(capsys.readouterr().out)
    assert set(r) >= {"successes_mean", "successes_std", "per_seed", "lost_share"}


@pytest.mark.slow
@pytest.mark.parametrize(
    "argv, msg",
    [
        (["manip", "evaluate", "--policy", "/no/such", "--pose-source", "gt"], "--policy"),
        (["manip", "evaluate", "--pose-source", "noise:x"], "pose source"),
        (["manip", "tolerance", "--out", "x.png", "--mark", "bad"], "--mark"),
    ],
)
def test_cli_bad_input_is_one_line_exit_2(argv, msg, capsys, tiny_policy):
    if "--policy" not in argv:
        argv = [*argv[:2], "--policy", str(tiny_policy[0]), *argv[2:]]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert msg in err and len(err.splitlines()) == 1


@pytest.mark.slow
def test_bench_manip_reports_every_figure():
    from argparse import Namespace

    from kinefuse.control.bench import bench_manip

    out = bench_manip("cpu", Namespace(quick=True))
    for key in (
        "reset_ms",
        "gt_steps_per_s",
        "train_steps_per_s",
        "tracker_step_ms_median",
        "tracker_steps_per_s",
    ):
        assert out[key] > 0, key


@pytest.fixture(scope="module")
def tiny_robust(tiny_policy, tmp_path_factory):
    out = tmp_path_factory.mktemp("robust") / "p"
    cfg = PPOConfig(
        timesteps=128,
        n_envs=1,
        n_steps=64,
        batch_size=32,
        n_epochs=1,
        net_arch=[16],
        pose_source="noise-range:2,20",
        asymmetric=True,
        init=str(tiny_policy[0]),
    )
    meta = train_policy(out, cfg, log=lambda *a: None)
    return out, meta


@pytest.mark.slow
def test_asymmetric_warm_start_acts_and_values_as_its_ground_truth_policy(tiny_policy):
    import torch

    from kinefuse.control.env import N_POSE_OBS, ToolTipReorientEnv
    from kinefuse.control.policy import _build_policy, _warm_start

    gt, _ = load_policy(tiny_policy[0])
    env = ToolTipReorientEnv("gt", max_steps=5, privileged=True)
    o, _ = env.reset(seed=3)
    n = env.n_actor_obs
    p = _build_policy((env.observation_space, env.action_space), [16], -1.0, n)
    _warm_start(p, str(tiny_policy[0]), n)
    with torch.no_grad():
        assert np.allclose(gt.predict(o[:n], deterministic=True)[0], p.predict(o, deterministic=True)[0])
        v_gt = gt.predict_values(torch.as_tensor(o[:n])[None]).item()
        o_noisy = o.copy()
        o_noisy[n - N_POSE_OBS : n] += 0.3  # the critic reads the true pose, not the observed one
        assert p.predict_values(torch.as_tensor(o_noisy)[None]).item() == pytest.approx(v_gt, abs=1e-5)
        o2 = o.copy()
        o2[n:] += 5.0  # the actor never reads the true pose
        assert np.array_equal(p.predict(o2, deterministic=True)[0], p.predict(o, deterministic=True)[0])
    env.close()


@pytest.mark.slow
def test_robust_policy_loads_and_evaluates_with_its_privileged_env(tiny_robust):
    out, meta = tiny_robust
    assert meta["pose_source"] == "noise-range:2,20" and meta["n_actor_obs"] == meta["obs_dim"] - 28
    policy, _ = load_policy(out)
    r = evaluate_source(policy, "noise:1,10", episodes=1, seeds=1, max_steps=4, progress=False)
    assert r["episodes"][0][0]["steps"] == 4


@pytest.mark.slow
def test_warm_start_from_a_policy_that_does_not_fit_is_refused(tiny_policy, tmp_path):
    from kinefuse.errors import InputError

    cfg = PPOConfig(
        timesteps=64, n_envs=1, n_steps=64, batch_size=32, n_epochs=1, net_arch=[8], init=str(tiny_policy[0])
    )
    with pytest.raises(InputError, match="--init"):
        train_policy(tmp_path / "p", cfg, log=lambda *a: None)


def test_shipped_policies_load_and_the_robust_one_reads_no_true_pose():
    from kinefuse.control.env import N_POSE_OBS, ToolTipReorientEnv

    gt, meta_gt = load_policy("reorient-cpu")
    robust, meta = load_policy("robust-cpu")
    assert not gt.kinefuse_privileged and robust.kinefuse_privileged
    assert meta["n_actor_obs"] == meta_gt["obs_dim"] and meta["obs_dim"] == meta_gt["obs_dim"] + N_POSE_OBS
    env = ToolTipReorientEnv("noise:1,10", max_steps=3, privileged=True)
    o, _ = env.reset(seed=0)
    o2 = o.copy()
    o2[meta["n_actor_obs"] :] = 0.0
    assert np.array_equal(robust.predict(o, deterministic=True)[0], robust.predict(o2, deterministic=True)[0])
    env.close()

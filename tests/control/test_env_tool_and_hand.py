"""Issue 15: the manipulation environment takes any tool (a built-in name, a mesh file, a record, a Tool) and
any hand (a HandSpec); `manip evaluate` with a tracker builds it with that run's tool and hand, and a policy
trained for another hand is refused. Our hand and the pencil keep their trajectories bit for bit."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import trimesh

from kinefuse.cli.main import main
from kinefuse.control.env import ToolTipReorientEnv
from kinefuse.control.evaluate import evaluate_source
from kinefuse.control.policy import load_policy
from kinefuse.errors import InputError
from kinefuse.hand import load_hand
from kinefuse.hand.constants import TRI_HAND_URDF
from kinefuse.objects import get_tool, spec_record


@pytest.fixture(scope="module")
def capsule(tmp_path_factory):
    """A capsule mesh in metres, 13.6 cm long."""
    path = tmp_path_factory.mktemp("capsule") / "capsule.stl"
    trimesh.creation.capsule(height=0.12, radius=0.008, count=[16, 16]).export(path)
    return path


@pytest.fixture(scope="module")
def capsule_run(tiny_run, capsule, tmp_path_factory):
    """tiny_run's model with a config.json that says it was trained on the capsule (what the manipulation
    evaluation reads to build its environment)."""
    run = tmp_path_factory.mktemp("capsule_run") / "run"
    shutil.copytree(tiny_run, run)
    config = json.loads((run / "config.json").read_text())
    config["tool"], config["tool_record"] = "capsule", spec_record(str(capsule))
    (run / "config.json").write_text(json.dumps(config))
    return run


def _rollout(env, policy, seed: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    obs, _ = env.reset(seed=seed)
    out, rewards = [obs], []
    for _ in range(steps):
        obs, r, *_ = env.step(policy.predict(obs, deterministic=True)[0])
        out.append(obs)
        rewards.append(r)
    return np.stack(out), np.array(rewards)


@pytest.mark.slow
def test_our_hand_and_the_pencil_given_as_objects_or_a_record_keep_the_trajectory():
    policy, _ = load_policy("reorient-cpu")
    ref = _rollout(ToolTipReorientEnv("gt"), policy, 0, 40)
    for kw in (
        {"tool": get_tool("pencil"), "hand": load_hand()},
        {"tool": spec_record("pencil")},
        {"tool": "pencil", "hand": load_hand()},
    ):
        got = _rollout(ToolTipReorientEnv("gt", **kw), policy, 0, 40)
        assert all(np.array_equal(a, b) for a, b in zip(ref, got, strict=True)), kw


@pytest.mark.slow
def test_a_mesh_file_a_record_or_a_tool_object(capsule):
    env = ToolTipReorientEnv("gt", tool=str(capsule), max_steps=3)
    assert env.tool.name == "capsule" and env.tool_record["source"]["mesh"] == str(capsule.resolve())
    env.reset(seed=0)
    assert env.step(np.zeros(16, np.float32))[0].shape == env.observation_space.shape
    by_record = ToolTipReorientEnv("gt", tool=env.tool_record)
    assert by_record.tool is env.tool and by_record.tool_record == env.tool_record
    assert ToolTipReorientEnv("gt", tool=get_tool("marker")).tool_record["signature"]["name"] == "marker"


@pytest.mark.parametrize(
    ("kw", "msg"),
    [
        ({"tool": "no-such-tool"}, "tool 'no-such-tool': not a built-in tool"),
        ({"tool": "/nowhere/tool.stl"}, "no such mesh file"),
        ({"tool": 3}, "tool: expected a built-in name"),
        ({"hand": "hand.urdf"}, "hand: expected a HandSpec"),
        ({"hand": "x", "hand_urdf": "y"}, "not both"),
    ],
)
def test_bad_tools_and_hands_are_refused_in_one_line(kw, msg):
    with pytest.raises(InputError, match=msg) as exc:
        ToolTipReorientEnv("gt", **kw)
    assert "\n" not in str(exc.value)


def test_another_hand_sizes_the_actions_and_a_policy_for_ours_is_refused():
    tri = load_hand(TRI_HAND_URDF)
    env = ToolTipReorientEnv("gt", hand=tri, max_steps=2)
    assert env.action_space.shape == (9,)
    env.reset(seed=0)
    env.step(np.zeros(9, np.float32))
    policy, _ = load_policy("reorient-cpu")
    with pytest.raises(InputError) as exc:
        evaluate_source(policy, "gt", episodes=1, seeds=1, max_steps=2, progress=False, hand=tri)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("--policy reorient-cpu: hand 'tri_hand'") and "9 joints" in msg


@pytest.mark.slow
def test_a_tracker_source_builds_the_env_with_the_runs_tool(capsule_run):
    policy, _ = load_policy("reorient-cpu")
    spec = f"tracker:{capsule_run}"
    r = evaluate_source(policy, spec, episodes=1, seeds=1, max_steps=2, image_size=(96, 72), progress=False)
    assert r["episodes"][0][0]["steps"] == 2
    with pytest.raises(InputError, match=r"pose source tracker:.*tool 'pencil' is not the tool"):
        evaluate_source(policy, spec, 0.0, 1, 1, 2, (96, 72), progress=False, tool="pencil")


def test_cli_tool_flag_is_checked(capsys):
    argv = ["manip", "evaluate", "--pose-source", "gt", "--tool", "no-such.stl", "--episodes", "1"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--tool no-such.stl: no such mesh file" in err, err

"""`kinefuse hand`: text and JSON descriptions."""

from __future__ import annotations

import json

import numpy as np

from kinefuse.cli.main import main
from kinefuse.hand import PAIR_FEATURE_NAMES, TRI_HAND_URDF


def test_text_description(capsys):
    assert main(["hand"]) == 0
    out = capsys.readouterr().out
    assert "4 fingers, 16 joints" in out
    for name in ("index", "middle", "ring", "thumb"):
        assert f"finger {name}:" in out
        assert f"{name}_joint_3" in out
    assert out.count("F/T contact") == 4
    assert "[+0.263, +1.396] rad" in out  # thumb rotation limits
    for feature in PAIR_FEATURE_NAMES:
        assert f"    {feature}\n" in out


def test_json_description(hand, capsys):
    assert main(["hand", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["n_fingers"] == 4 and data["n_joints"] == 16
    assert data["ft_joints"] == [f"{n}_joint_3" for n in ("index", "middle", "ring", "thumb")]
    assert data["contact_joints"] == data["ft_joints"]
    assert [j["name"] for f in data["fingers"] for j in f["joints"]] == list(hand.joint_names)
    assert data["fingers"][3]["joints"][0]["lower_rad"] == 0.263
    assert data["pair_feature_names"] == list(PAIR_FEATURE_NAMES)
    np.testing.assert_allclose(data["pair_features"], hand.pair_features, atol=1e-6)


def test_json_other_hand(capsys):
    assert main(["hand", "--urdf", str(TRI_HAND_URDF), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["n_fingers"] == 3 and data["n_joints"] == 9
    assert np.asarray(data["pair_features"]).shape == (3, 3, len(PAIR_FEATURE_NAMES))

"""Bad hand input: InputError from load_hand, one line and exit code 2 from `kinefuse hand`."""

from __future__ import annotations

import pytest

from kinefuse.cli.main import main
from kinefuse.errors import InputError
from kinefuse.hand import KINEFUSE_HAND_URDF, load_hand

SCHEMA = "kinefuse.hand.sensing/1"


def _case(name, write, tiny):
    """(urdf path, sensing path or None, words the message must contain) for one bad input."""
    two = tiny.robot(tiny.finger("a", 0.02), tiny.finger("b", -0.02))
    if name == "not_xml":
        return write("bad.urdf", "this is { not xml"), None, ["bad.urdf", "not an XML"]
    if name == "missing_file":
        return write("x.txt", "").with_name("missing.urdf"), None, ["missing.urdf", "not found"]
    if name == "not_robot":
        return write("bad.urdf", "<sdf><model/></sdf>"), None, ["bad.urdf", "<robot>"]
    if name == "no_revolute":
        return (
            write("fixed.urdf", tiny.robot(tiny.finger("a", 0.0, "fixed"))),
            None,
            ["fixed.urdf", "no revolute"],
        )
    if name == "prismatic":
        return write("p.urdf", tiny.robot(tiny.finger("a", 0.0, "prismatic"))), None, ["p.urdf", "prismatic"]
    if name == "no_limit":
        text = two.replace('<limit lower="-1" upper="1" effort="1" velocity="1"/>', "", 1)
        return write("nolim.urdf", text), None, ["nolim.urdf", "a_j0", "limit"]
    if name == "finger_without_tip":
        layout = {"schema": SCHEMA, "fingers": [{"name": "a", "tip_link": "a_tip"}]}
        return write("two.urdf", two), write("s.json", layout), ["s.json", "b_tip", "no tip link"]
    if name == "sensing_finger_without_tip_key":
        layout = {"schema": SCHEMA, "fingers": [{"name": "a"}, {"name": "b", "tip_link": "b_tip"}]}
        return write("two.urdf", two), write("s.json", layout), ["s.json", "no tip_link"]
    if name == "sensing_unknown_link":
        layout = {"schema": SCHEMA, "fingers": [{"name": "a", "tip_link": "nope"}, {"tip_link": "b_tip"}]}
        return write("two.urdf", two), write("s.json", layout), ["s.json", "'nope'", "not a link"]
    if name == "sensing_unknown_joint":
        fingers = [{"tip_link": "a_tip", "ft_joints": ["a_j9"]}, {"tip_link": "b_tip"}]
        layout = {"schema": SCHEMA, "fingers": fingers}
        return write("two.urdf", two), write("s.json", layout), ["s.json", "'a_j9'", "does not exist"]
    if name == "sensing_joint_of_other_finger":
        fingers = [{"tip_link": "a_tip", "ft_joints": ["b_j1"]}, {"tip_link": "b_tip"}]
        layout = {"schema": SCHEMA, "fingers": fingers}
        return write("two.urdf", two), write("s.json", layout), ["s.json", "'b_j1'", "not an actuated joint"]
    if name == "sensing_unknown_palm":
        layout = {
            "schema": SCHEMA,
            "palm_link": "wrist",
            "fingers": [{"tip_link": "a_tip"}, {"tip_link": "b_tip"}],
        }
        return write("two.urdf", two), write("s.json", layout), ["s.json", "'wrist'"]
    if name == "sensing_not_json":
        return write("two.urdf", two), write("s.json", "{fingers: ["), ["s.json", "JSON"]
    if name == "sensing_bad_schema":
        layout = {"schema": "v0", "fingers": [{"tip_link": "a_tip"}]}
        return write("two.urdf", two), write("s.json", layout), ["s.json", "schema"]
    if name == "sensing_missing_file":
        return write("two.urdf", two), write("x.txt", "").with_name("none.json"), ["none.json", "not found"]
    if name == "sensing_bad_radius":
        layout = {
            "schema": SCHEMA,
            "fingers": [{"tip_link": "a_tip", "tip_radius_m": -1}, {"tip_link": "b_tip"}],
        }
        return write("two.urdf", two), write("s.json", layout), ["s.json", "tip_radius_m"]
    if name == "two_roots":
        text = two.replace(
            '<parent link="palm"/><child link="b_l0"/>', '<parent link="b_l0"/><child link="b_l0"/>'
        )
        return write("loop.urdf", text), None, ["loop.urdf", "tree"]
    raise AssertionError(name)


CASES = [
    "not_xml",
    "missing_file",
    "not_robot",
    "no_revolute",
    "prismatic",
    "no_limit",
    "finger_without_tip",
    "sensing_finger_without_tip_key",
    "sensing_unknown_link",
    "sensing_unknown_joint",
    "sensing_joint_of_other_finger",
    "sensing_unknown_palm",
    "sensing_not_json",
    "sensing_bad_schema",
    "sensing_missing_file",
    "sensing_bad_radius",
    "two_roots",
]


@pytest.mark.parametrize("case", CASES)
def test_load_hand_raises_input_error(case, write, tiny):
    urdf, sensing, words = _case(case, write, tiny)
    with pytest.raises(InputError) as info:
        load_hand(urdf, sensing)
    message = str(info.value)
    assert "\n" not in message
    for word in words:
        assert word in message


@pytest.mark.parametrize("case", CASES)
def test_cli_exit_code_2(case, write, tiny, capsys):
    urdf, sensing, words = _case(case, write, tiny)
    argv = ["hand", "--urdf", str(urdf)] + ([] if sensing is None else ["--sensing", str(sensing)])
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("kinefuse hand: error: ") and words[0] in lines[0]
    assert "Traceback" not in captured.err


def test_sensing_of_another_hand_is_rejected(write):
    # the KineFuse layout names links the tri hand does not have
    from kinefuse.hand import TRI_HAND_URDF, default_sensing_path

    with pytest.raises(InputError, match="index_tip"):
        load_hand(TRI_HAND_URDF, default_sensing_path(KINEFUSE_HAND_URDF))

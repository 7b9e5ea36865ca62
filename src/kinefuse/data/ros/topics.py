"""The topic map: which topic of a recording holds which stream, message types, alignment tolerances."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from kinefuse.errors import InputError

IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH = "geometry_msgs/msg/WrenchStamped"
POSE = "geometry_msgs/msg/PoseStamped"
TF = "tf2_msgs/msg/TFMessage"

NS = 1_000_000_000  # header stamps are integer nanoseconds


@dataclass(frozen=True)
class TopicMap:
    """Where each stream is in a recording, and the alignment tolerances.

    Attributes:
        color: sensor_msgs/Image, rgb8/bgr8/rgba8/bgra8.
        depth: sensor_msgs/Image aligned to colour, 16UC1/mono16 (mm) or 32FC1 (m); 0 or NaN = invalid.
        camera_info: sensor_msgs/CameraInfo of the colour camera (K from the first message).
        joint_states: sensor_msgs/JointState with every hand joint by name (velocity may be empty: then it is
            the finite difference of the aligned positions).
        contact: sensor_msgs/JointState, `name` = joints whose child link carries a contact sensor, `position`
            0/1; None = the hand has no contact sensors (contact is 0).
        wrench: geometry_msgs/WrenchStamped per F/T joint, force in the joint's child-link frame: a pattern
            with "{joint}" (default: one topic per F/T joint of the hand) or a {joint name: topic} dict.
        ground_truth: geometry_msgs/PoseStamped of the tool in the camera frame; optional (absent: no errors,
            only the proxy metrics).
        initial_pose: PoseStamped whose first message starts the track; None = the first ground-truth pose.
        tf_static: tf2_msgs/TFMessage; the palm pose in the camera frame is its chain camera -> palm_frame
            (only used to draw the hand; identity when absent).
        camera_frame: frame id of the camera; None = the CameraInfo's header.frame_id.
        palm_frame: frame id of the palm; None = the hand's palm link.
        max_image_skew_s: largest |depth stamp - colour stamp|.
        max_age_s: largest age of a haptic or pose sample at a camera frame.
    """

    color: str = "/camera/color/image_raw"
    depth: str = "/camera/aligned_depth_to_color/image_raw"
    camera_info: str = "/camera/color/camera_info"
    joint_states: str = "/joint_states"
    contact: str | None = "/hand/contact"
    wrench: str | dict[str, str] = "/hand/ft/{joint}"
    ground_truth: str | None = "/tool/pose_gt"
    initial_pose: str | None = None
    tf_static: str | None = "/tf_static"
    camera_frame: str | None = None
    palm_frame: str | None = None
    max_image_skew_s: float = 0.005
    max_age_s: float = 0.1
    extra: dict = field(default_factory=dict, repr=False, compare=False)

    def wrench_topics(self, ft_joints: list[str]) -> dict[str, str]:
        """{joint name: topic} of the F/T sensors."""
        if isinstance(self.wrench, dict):
            return dict(self.wrench)
        return {j: self.wrench.format(joint=j) for j in ft_joints}


DEFAULT_TOPICS = TopicMap()
_STR_OR_NONE = ("contact", "ground_truth", "initial_pose", "tf_static", "camera_frame", "palm_frame")


def _parse_problem(exc: Exception) -> str:
    """A parser's error in one line: a YAML error's problem and where it is ("line 2, column 3: expected
    <block end>, but found ..."), else the message with its line breaks folded."""
    problem, mark = getattr(exc, "problem", None), getattr(exc, "problem_mark", None)
    if problem and mark is not None:
        return f"line {mark.line + 1}, column {mark.column + 1}: {' '.join(str(problem).split())}"
    return " ".join(str(exc).split()) or type(exc).__name__


def load_topic_map(path: str | os.PathLike | None) -> TopicMap:
    """The topic map of a YAML or JSON file (keys of `TopicMap`; any key left out keeps its default).

    Raises:
        InputError: the file is missing or unreadable, or has an unknown key or a value of the wrong type.
    """
    if path is None:
        return DEFAULT_TOPICS
    path = Path(path)
    where = f"--topics {path}"
    if not path.is_file():
        raise InputError(f"{where}: file does not exist")
    try:
        text = path.read_text(encoding="utf-8")
        if path.suffix == ".json":
            data = json.loads(text)
        else:
            from ruamel.yaml import YAML

            data = YAML(typ="safe", pure=True).load(text)
    except Exception as exc:  # noqa: BLE001 - any parse failure is the user's file
        raise InputError(
            f"{where}: not valid {'JSON' if path.suffix == '.json' else 'YAML'} ({_parse_problem(exc)})"
        ) from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise InputError(f"{where}: expected a mapping of keys to topics, got {type(data).__name__}")
    known = {f.name for f in fields(TopicMap)} - {"extra"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise InputError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(sorted(known))})")
    for key, value in data.items():
        if key in ("max_image_skew_s", "max_age_s"):
            if not isinstance(value, int | float) or isinstance(value, bool) or not value > 0:
                raise InputError(f"{where}: {key} must be a number > 0, got {value!r}")
        elif key == "wrench":
            ok = isinstance(value, str) or (
                isinstance(value, dict)
                and all(isinstance(k, str) and isinstance(v, str) for k, v in value.items())
            )
            if not ok:
                raise InputError(
                    f"{where}: wrench must be a topic pattern with {{joint}} or a joint -> topic map"
                )
        elif not (isinstance(value, str) or (value is None and key in _STR_OR_NONE)):
            raise InputError(
                f"{where}: {key} must be a topic name{' or null' if key in _STR_OR_NONE else ''}"
            )
    return replace(DEFAULT_TOPICS, **data)

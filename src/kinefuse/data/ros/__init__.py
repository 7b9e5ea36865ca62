"""ROS 2 recordings in and out: read an MCAP file or a rosbag2 folder into episode arrays, export an episode.

A recording holds the wrist camera's colour image and aligned depth (sensor_msgs/Image), its CameraInfo, the
hand's JointState, one geometry_msgs/WrenchStamped per F/T sensor, a contact topic (a JointState whose `name`
lists the joints carrying a contact sensor and whose `position` is 0/1), and optionally a ground-truth tool
pose (geometry_msgs/PoseStamped in the camera frame) and /tf_static (for the palm pose). Which topic is which
is a `TopicMap`, read from a YAML or JSON file (`load_topic_map`); every key has a default (`DEFAULT_TOPICS`).

Time alignment (`read_recording`): the colour frames define the camera clock (header stamps). Depth is the
message nearest in time, at most `max_image_skew_s` away. Each haptic stream contributes its latest message
stamped at or before the frame and at most `max_age_s` old, as a tracker running live would see it; the tau
history of `kinefuse.data.haptics` is then built at the camera rate from these per-frame samples. A
joint-state or contact gap is an error; a missing, stale or non-finite wrench marks that sensor
`ft_available = 0` for the frame (the paper's sensor-failure case). Missing topics, wrong message types or
encodings, unsynchronised streams and header stamps that go backwards raise `InputError` naming the topic.

Reading and writing use the pure-Python `rosbags` package; no ROS installation is needed.

The modules, by concern: `topics` (the topic map, message types), `decode` (messages to arrays), `align`
(streams sampled at the camera frames), `read` (`read_recording`), `write` (`write_recording`,
`export_episode`). Import from `kinefuse.data.ros`; the names below are its interface.
"""

from kinefuse.data.ros.decode import COLOUR_ENCODINGS, DEPTH_ENCODINGS, decode_colour, decode_depth
from kinefuse.data.ros.decode import _typestore as _typestore  # tests write recordings with it
from kinefuse.data.ros.read import frames_of_recording, is_recording, read_recording
from kinefuse.data.ros.topics import (
    CAMERA_INFO,
    DEFAULT_TOPICS,
    IMAGE,
    JOINT_STATE,
    NS,
    POSE,
    TF,
    WRENCH,
    TopicMap,
    load_topic_map,
)
from kinefuse.data.ros.write import CAMERA_FRAME, EXPORT_START_NS, export_episode, write_recording

__all__ = [
    "CAMERA_FRAME",
    "CAMERA_INFO",
    "COLOUR_ENCODINGS",
    "DEFAULT_TOPICS",
    "DEPTH_ENCODINGS",
    "EXPORT_START_NS",
    "IMAGE",
    "JOINT_STATE",
    "NS",
    "POSE",
    "TF",
    "WRENCH",
    "TopicMap",
    "decode_colour",
    "decode_depth",
    "export_episode",
    "frames_of_recording",
    "is_recording",
    "load_topic_map",
    "read_recording",
    "write_recording",
]

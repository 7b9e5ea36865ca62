"""The hand: `HandSpec` from any URDF and its sensing layout, finger-pair graph features, our hand's URDF.

`load_hand()` loads the KineFuse hand (`assets/kinefuse_hand.urdf`, Allegro Hand v3 class, 16 DoF); its palm
frame and grasp side are described in `kinefuse.hand.constants`. See docs/hand.md.
"""

from kinefuse.hand.constants import KINEFUSE_HAND_URDF, TRI_HAND_URDF
from kinefuse.hand.features import PAIR_FEATURE_NAMES
from kinefuse.hand.load import default_sensing_path, load_hand
from kinefuse.hand.sensing import SENSING_SCHEMA, FingerSensing, SensingLayout, load_sensing
from kinefuse.hand.signature import (
    hand_from_record,
    hand_record,
    hand_signature,
    record_signature,
    signature_difference,
)
from kinefuse.hand.spec import CollisionShape, FingerSpec, HandSpec

__all__ = [
    "KINEFUSE_HAND_URDF",
    "PAIR_FEATURE_NAMES",
    "SENSING_SCHEMA",
    "TRI_HAND_URDF",
    "CollisionShape",
    "FingerSensing",
    "FingerSpec",
    "HandSpec",
    "SensingLayout",
    "default_sensing_path",
    "hand_from_record",
    "hand_record",
    "hand_signature",
    "load_hand",
    "load_sensing",
    "record_signature",
    "signature_difference",
]

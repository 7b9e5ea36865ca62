"""Asset paths and frame conventions of the hands shipped with KineFuse.

Palm frame of the KineFuse hand (`kinefuse_hand.urdf`): origin at the centre of the palm box (0.04 x 0.11 x
0.10 m); +z points along the fingers (wrist to fingertips); +x is the palm normal on the grasp side: the
fingers flex toward +x, the thumb opposes them from +x, and the held object sits at +x in front of the palm;
+y = z x x points from the ring finger to the index finger (the thumb is on the +y side). A camera looking at
the grasp side sits at +x (and usually a little +z) looking toward -x.
"""

from __future__ import annotations

from pathlib import Path

ASSETS_DIR = Path(__file__).resolve().parent / "assets"
KINEFUSE_HAND_URDF = ASSETS_DIR / "kinefuse_hand.urdf"
TRI_HAND_URDF = ASSETS_DIR / "tri_hand.urdf"
SENSING_SUFFIX = ".sensing.json"  # the sensing layout of `<stem>.urdf` is `<stem>.sensing.json`

# Palm-frame axes of the KineFuse hand (unit vectors, palm frame).
PALM_GRASP_AXIS = (
    1.0,
    0.0,
    0.0,
)  # palm normal on the grasp side: fingers flex toward it, the object sits here
PALM_FINGER_AXIS = (0.0, 0.0, 1.0)  # along the extended fingers, wrist to fingertips
PALM_LATERAL_AXIS = (0.0, 1.0, 0.0)  # ring -> index (thumb side)

PALM_LINK = "palm"
FINGER_NAMES = ("index", "middle", "ring", "thumb")  # HandSpec finger order of the KineFuse hand
PALM_HALF_EXTENTS_M = (0.02, 0.055, 0.05)  # palm box half sizes along x, y, z (m)

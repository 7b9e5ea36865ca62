"""Names and constants of the simulated scene, in one place (as mujoco_playground's `*_constants.py`).

Every MuJoCo element the simulator reads or writes is found by one of these names; per-joint and per-finger
names are built with the functions below from the HandSpec names, so the scene works for any URDF hand. Units
are in the names or the comments.
"""

from __future__ import annotations

# --- physics ---
# physics step at most; the step is 1 / (fps * n) with n = ceil(1 / (fps * MAX_TIMESTEP_S))
MAX_TIMESTEP_S = 0.002  # (seconds)
CAMERA_FPS_DEFAULT = 30  # (Hz) camera rate: 17 steps of 1.96 ms per frame at 30 Hz
GRAVITY_M_S2 = (0.0, 0.0, -9.81)  # (m/s^2) world z up
IMPRATIO = 10.0  # elliptic-cone friction impedance ratio (less slip in grasps)
CONTACT_SOLREF = (0.005, 1.0)  # (timeconst s, damping ratio) of hand and tool geoms: stiff contacts
CONTACT_SOLIMP = (0.99, 0.999, 0.0005, 0.5, 2.0)  # impedance: keeps finger-tool penetration well under 2 mm
TOOL_FRICTION = (1.0, 0.01, 0.0005)  # (sliding, torsional m, rolling m) with condim 6
HAND_FRICTION = (1.0, 0.01, 0.0005)
TOOL_CONDIM = 6
# (kg m^2 on rotations, kg on translations) free-joint armature of the tool: numerical regularisation so that
# a thin tool's tiny roll inertia (2e-8 kg m^2 for the pencil) does not chatter between stiff finger contacts
TOOL_ARMATURE = 5e-6
TOOL_DENSITY_KG_M3 = 600.0  # wood-like pencil; mass from the collision parts
JOINT_DAMPING_NM_S_RAD = 0.05  # (N m s / rad) added to every hand joint
JOINT_ARMATURE_KG_M2 = 2e-4  # (kg m^2) reflected rotor inertia, for stability of light links
ACTUATOR_KP_NM_RAD = 1.2  # (N m / rad) position actuators, a ~0.5 kg hand
ACTUATOR_KV_NM_S_RAD = 0.03  # (N m s / rad)
ACTUATOR_FORCE_LIMIT_NM = 0.6  # (N m) torque limit of each joint actuator

# --- names ---
TOOL_BODY = "tool"
TOOL_JOINT = "tool_free"
TOOL_VISUAL_GEOM = "tool_visual"
TOOL_MATERIAL = "tool_material"
TOOL_TEXTURE = "tool_texture"
TOOL_MESH_VISUAL = "tool_mesh_visual"
CAMERA = "wrist_cam"
LIGHT_PREFIX = "light_"
FLOOR_GEOM = "background_floor"
FLOOR_TEXTURE = "background_texture"
FLOOR_MATERIAL = "background_material"
OCCLUDER_PREFIX = "occluder_"


def tool_collision_geom(i: int) -> str:
    """Name of the i-th convex collision part of the tool."""
    return f"tool_col_{i}"


def tool_collision_mesh(i: int) -> str:
    return f"tool_mesh_col_{i}"


def actuator(joint: str) -> str:
    """Position actuator driving hand joint `joint`."""
    return f"act_{joint}"


def touch_site(finger: str) -> str:
    """Site enclosing the fingertip sphere of `finger`."""
    return f"touch_site_{finger}"


def touch_sensor(finger: str) -> str:
    """Touch sensor (normal force sum, N) on the fingertip site of `finger`."""
    return f"touch_{finger}"


def ft_site(joint: str) -> str:
    """Site at the origin of the child link of F/T joint `joint`."""
    return f"ft_site_{joint}"


def ft_sensor(joint: str) -> str:
    """3-axis force sensor (N, child-link frame) on the child link of F/T joint `joint`."""
    return f"ft_{joint}"


def joint_pos_sensor(joint: str) -> str:
    return f"q_{joint}"


def joint_vel_sensor(joint: str) -> str:
    return f"qdot_{joint}"


# --- geom groups (rendering shows 1, 2 and 4; the tool alone is group 2 only) ---
GROUP_HAND_COLLISION = 0  # URDF collision geoms (MuJoCo's URDF import puts them in group 0): not rendered
GROUP_HAND_VISUAL = 1  # URDF visual geoms (MuJoCo's URDF import: group 1)
GROUP_TOOL_VISUAL = 2  # coloured tool meshes (moved here from kinefuse.objects' group 1)
GROUP_TOOL_COLLISION = 3  # tool convex parts (kinefuse.objects.mjspec.COLLISION_GROUP): not rendered
GROUP_OCCLUDER = 4
GROUP_BACKGROUND = 5  # textured floor far below the hand (visual only)
RENDER_GROUPS = (GROUP_HAND_VISUAL, GROUP_TOOL_VISUAL, GROUP_OCCLUDER, GROUP_BACKGROUND)

# --- camera (D435i-like colour stream) ---
FX_PX_AT_480 = 615.0  # (px) focal length at 640x480; scaled with the image height
CAMERA_ZNEAR_M = 0.01  # (m) near clip (MuJoCo map.znear is relative to the extent; set from this)
CAMERA_ZFAR_M = 3.0  # (m) far clip
CAMERA_DISTANCE_RANGE_M = (0.25, 0.40)  # (m) camera-to-grasp distance, sampled per episode
CAMERA_JITTER_POS_M = 0.01  # (m) std of per-episode camera position jitter
CAMERA_JITTER_ROT_DEG = 2.0  # (deg) std of per-episode camera orientation jitter

# --- depth model (docs/simulation.md) ----------------------------------------------------------------------
DEPTH_MIN_M = 0.15  # (m) below: invalid (0), D435i-like minimum range
DEPTH_MAX_M = 2.5  # (m) above (and background): invalid (0)
DEPTH_NOISE_STD_AT_0_3M = 0.0015  # (m) noise std at 0.3 m; std = k z^2 with k = this / 0.3^2
DEPTH_QUANTUM_M = 0.0005  # (m) depth unit after noise
DEPTH_GRAZING_START_DEG = 70.0  # (deg) view-ray/normal angle where grazing holes start
DEPTH_GRAZING_FULL_DEG = 85.0  # (deg) angle where every pixel is a hole
DEPTH_EDGE_JUMP_M = 0.01  # (m) neighbour depth jump that marks a depth edge
DEPTH_EDGE_DROP_PROB = 0.6  # probability that an edge pixel (dilated 1 px) is a hole
DEPTH_SPECKLE_PROB = 0.002  # probability of an isolated random hole

# --- haptics ---
CONTACT_THRESHOLD_N = 0.05  # (N) touch-sensor normal force above which the fingertip is "in contact"
TOUCH_SITE_MARGIN_M = 0.0015  # (m) touch site radius = fingertip radius + this
FT_NOISE_STD_RANGE_N = (0.005, 0.03)  # (N) per-episode force-sensor noise std, sampled uniformly

# --- episode end ---
DROP_DISTANCE_M = 0.12  # (m) tool centre farther than this from the grasp centre: dropped
DROP_NO_CONTACT_FRAMES = 15  # frames with no finger-tool contact at all: dropped
SETTLE_TIME_S = 0.4  # (s) grasp closing before frame 0
# fraction of the tool's weight carried by the guide (MuJoCo body gravcomp), sampled per episode
TOOL_GRAVCOMP_RANGE = (0.6, 1.0)

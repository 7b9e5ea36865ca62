"""`EpisodeConfig`: what one simulated episode is (tool, length, camera, occluders, motion), validated."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

from kinefuse.errors import InputError
from kinefuse.sim import constants as C

OCCLUDER_MODES = ("none", "physical", "windows")


@dataclass(frozen=True)
class EpisodeConfig:
    """One simulated episode.

    Attributes:
        tool: a built-in tool name (`kinefuse.objects.TOOL_NAMES`) or a mesh file (.obj, .stl, .ply, .glb,
            .gltf; `kinefuse.objects.resolve_tool`).
        tool_scale: a mesh file's units in metres (0.001 for millimetres); 1 for a built-in tool.
        tool_symmetry: a mesh file's symmetry, "none" or "axis"; None = "none" (a built-in has its own).
        frames: number of camera frames T (>= 1).
        occluders: "none" (clean), "physical" (static primitives between camera and tool) or "windows"
            (no static primitive; a moving occluder that hides most of the tool in 1-2 windows of 1-2 s, the
            hidden windows, docs/simulation.md).
        motion: motion source name in `kinefuse.sim.motions.MOTIONS`.
        width, height: image size, px, at render_scale 1 (D435i-like colour stream at 640x480).
        fps: camera rate, Hz; physics runs ceil(1 / (fps * 2 ms)) steps per frame.
        hand_urdf: URDF path of the hand; None = ours (`kinefuse.hand.load_hand()`).
        hand_sensing: its sensing file; None = `<urdf stem>.sensing.json` if there is one, else inferred.
        hand_palm: its palm link when that is not the URDF root (`load_hand(palm=...)`).
        package_path: folders searched for `package://` meshes before ROS_PACKAGE_PATH.
        depth_noise: apply the depth sensor model (False: clean metric depth, for tests and ablations).
        render_scale: images are rendered at round(width * s) x round(height * s) with K scaled alike
            (small images for tests).
    """

    tool: str = "pencil"
    frames: int = 150
    occluders: str = "none"
    motion: str = "guided"
    width: int = 640
    height: int = 480
    fps: float = C.CAMERA_FPS_DEFAULT
    hand_urdf: str | None = None
    depth_noise: bool = True
    render_scale: float = 1.0
    hand_sensing: str | None = None
    hand_palm: str | None = None
    package_path: tuple[str, ...] = ()
    tool_scale: float = 1.0
    tool_symmetry: str | None = None

    def __post_init__(self) -> None:
        from kinefuse.sim.motions import MOTIONS

        if not isinstance(self.tool, str) or not self.tool:
            raise InputError(f"EpisodeConfig.tool: must be a tool name or mesh file, got {self.tool!r}")
        from kinefuse.objects.record import check_scale

        object.__setattr__(self, "tool_scale", check_scale(self.tool_scale, "EpisodeConfig.tool_scale"))
        if self.tool_symmetry not in (None, "none", "axis"):
            raise InputError(
                f"EpisodeConfig.tool_symmetry: must be None, 'none' or 'axis', got {self.tool_symmetry!r}"
            )
        for name in ("frames", "width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"EpisodeConfig.{name}: must be a positive int, got {v!r}")
        if self.occluders not in OCCLUDER_MODES:
            raise InputError(
                f"EpisodeConfig.occluders: must be one of {OCCLUDER_MODES}, got {self.occluders!r}"
            )
        if self.motion not in MOTIONS:
            raise InputError(
                f"EpisodeConfig.motion: unknown motion {self.motion!r} (choose from {sorted(MOTIONS)})"
            )
        if (
            isinstance(self.fps, bool)
            or not isinstance(self.fps, int | float)
            or not (1.0 <= self.fps <= 500.0)
        ):
            raise InputError(f"EpisodeConfig.fps: must be a number in [1, 500] Hz, got {self.fps!r}")
        if self.hand_urdf is not None and not Path(self.hand_urdf).is_file():
            raise InputError(f"EpisodeConfig.hand_urdf: no such file {self.hand_urdf!r}")
        if self.hand_sensing is not None and not Path(self.hand_sensing).is_file():
            raise InputError(f"EpisodeConfig.hand_sensing: no such file {self.hand_sensing!r}")
        if (self.hand_sensing is not None or self.hand_palm is not None) and self.hand_urdf is None:
            raise InputError("EpisodeConfig.hand_sensing / hand_palm: given without hand_urdf")
        object.__setattr__(self, "package_path", tuple(str(p) for p in self.package_path))
        if not isinstance(self.depth_noise, bool):
            raise InputError(f"EpisodeConfig.depth_noise: must be a bool, got {self.depth_noise!r}")
        s = self.render_scale
        if (
            isinstance(s, bool)
            or not isinstance(s, int | float)
            or not math.isfinite(s)
            or not (0.0 < s <= 4.0)
        ):
            raise InputError(f"EpisodeConfig.render_scale: must be in (0, 4], got {s!r}")
        w, h = self.image_size
        if w < 8 or h < 8:
            raise InputError(f"EpisodeConfig.render_scale: image {w}x{h} px is smaller than 8x8")

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) px of the rendered images, after render_scale."""
        return max(1, round(self.width * self.render_scale)), max(1, round(self.height * self.render_scale))

    @property
    def substeps(self) -> int:
        """Physics steps per camera frame."""
        return max(1, math.ceil(1.0 / (self.fps * C.MAX_TIMESTEP_S) - 1e-9))

    @property
    def timestep_s(self) -> float:
        """Physics step, s: exactly one frame period / substeps."""
        return 1.0 / (self.fps * self.substeps)

    def to_dict(self) -> dict:
        """JSON-able dict (for episode attributes)."""
        return dataclasses.asdict(self)

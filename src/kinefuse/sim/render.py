"""RGB-D and segmentation rendering of the wrist camera (MuJoCo offscreen, EGL or OSMesa).

Three OpenGL passes per frame, with MuJoCo's low-level API (the passes of `mujoco.Renderer`, fused):
1. RGB of the full scene (hand visual geoms, tool, occluders, background);
2. the same scene with segmentation colours (geom ids), read together with the depth buffer -> tool mask and
   depth;
3. segmentation of the tool alone (only geom group GROUP_TOOL_VISUAL shown), at half resolution when W and H
   are even (same frustum, a quarter of the pixels) -> the unoccluded silhouette, so visible_fraction =
   |visible tool| / |silhouette| with the visible mask pooled to 2x2 blocks (a block counts when >= 2 of its 4
   pixels show the tool).

Depth: MuJoCo renders reverse-Z (`mjDEPTH_ZEROFAR`); it is linearised here exactly as `mujoco.Renderer` does
(float64), giving the z coordinate along the optical axis in metres from the model's znear / zfar (extent 1).
tests/sim checks it against `mujoco.mj_ray`. Pixels with no surface read the far plane and are set to 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from kinefuse.errors import InputError
from kinefuse.sim import constants as C


@dataclass
class Frame:
    """One rendered frame.

    rgb: HxWx3 uint8; depth_m: HxW float32 clean depth, m (0 = no surface); mask: HxW uint8, 1 where the tool
    is visible; mask_alone: bool tool silhouette without hand and occluders (HxW, or H/2 x W/2 when
    rendered at half resolution); visible_fraction in [0, 1] (0 when the silhouette is empty).
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    mask: np.ndarray
    mask_alone: np.ndarray
    visible_fraction: float


class SceneRenderer:
    """Renders camera `camera` of `model`; the tool is the set of geoms `tool_geom_ids`.

    Args:
        model: compiled MjModel (offscreen buffer at least width x height).
        width, height: image size, px.
        tool_geom_ids: ids of the tool's visual geoms (segmentation -> mask).
        camera: camera name.
    """

    def __init__(self, model: mujoco.MjModel, width: int, height: int, tool_geom_ids, camera: str = C.CAMERA):
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise InputError(
                f"image size: {width}x{height} px exceeds the offscreen buffer "
                f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}"
            )
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cam_id < 0:
            raise InputError(f"camera: no camera named {camera!r} in the model")
        self.model = model
        self.width, self.height = int(width), int(height)
        self.tool_geom_ids = np.asarray(sorted(tool_geom_ids), dtype=np.int32)
        self._gl = mujoco.GLContext(self.width, self.height)
        self._gl.make_current()
        self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(model, maxgeom=max(1000, 4 * model.ngeom))
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = cam_id
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        # the tool-alone silhouette is rendered at half resolution when the size allows (same frustum)
        self._half = self.width % 2 == 0 and self.height % 2 == 0 and min(self.width, self.height) >= 32
        hw, hh = (self.width // 2, self.height // 2) if self._half else (self.width, self.height)
        self._rect_alone = mujoco.MjrRect(0, 0, hw, hh)
        self._ids_alone = np.empty((hh, hw, 3), np.uint8)
        self._opt_full = mujoco.MjvOption()
        self._opt_full.geomgroup[:] = 0
        for g in C.RENDER_GROUPS:
            self._opt_full.geomgroup[g] = 1
        self._opt_full.sitegroup[:] = 0
        self._opt_tool = mujoco.MjvOption()
        self._opt_tool.geomgroup[:] = 0
        self._opt_tool.geomgroup[C.GROUP_TOOL_VISUAL] = 1
        self._opt_tool.sitegroup[:] = 0
        near = np.float32(model.vis.map.znear * model.stat.extent)
        far = np.float32(model.vis.map.zfar * model.stat.extent)
        c = -(far + near) / (far - near)
        d = -(np.float32(2) * far * near) / (far - near)
        self._c = float(np.float32(-0.5) * c - np.float32(0.5))
        self._d = float(np.float32(-0.5) * d)
        self._far_m = float(far)
        self._rgb = np.empty((self.height, self.width, 3), np.uint8)
        self._ids = np.empty((self.height, self.width, 3), np.uint8)
        self._zbuf = np.empty((self.height, self.width), np.float32)
        self._z64 = np.empty((self.height, self.width), np.float64)

    def close(self) -> None:
        if self._gl is not None:
            self._gl.make_current()  # free this context's resources, not those of whichever is current
            self._con.free()
            self._gl.free()
            self._gl = None

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _update(self, data: mujoco.MjData, opt: mujoco.MjvOption, segment: bool) -> None:
        mujoco.mjv_updateScene(
            self.model, data, opt, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = segment
        self._scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = segment

    def _segids(self, rgb: np.ndarray) -> np.ndarray:
        if self._scene.ngeom < 255:  # ids fit in the red channel
            return rgb[..., 0]
        return (
            rgb[..., 0].astype(np.int32)
            | (rgb[..., 1].astype(np.int32) << 8)
            | (rgb[..., 2].astype(np.int32) << 16)
        )

    def _tool_lut(self) -> np.ndarray:
        """Boolean lookup: segmentation id (scene geom index + 1) -> is a tool geom."""
        n = self._scene.ngeom
        lut = np.zeros(n + 2, bool)
        tool = set(self.tool_geom_ids.tolist())
        geom_type = int(mujoco.mjtObj.mjOBJ_GEOM)
        for i in range(n):
            g = self._scene.geoms[i]
            if g.segid >= 0 and g.objtype == geom_type and g.objid in tool:
                lut[g.segid + 1] = True
        return lut

    def _linear_depth(self, zbuf: np.ndarray) -> np.ndarray:
        """Metric depth (HxW float32, rows flipped to image order, 0 = no surface) of a depth buffer as read.

        float64 d / (z + c), rounded to float32, as `mujoco.Renderer` does; in preallocated buffers."""
        z64 = self._z64
        np.copyto(z64, zbuf)  # float32 -> float64 is exact
        z64 += self._c
        np.divide(self._d, z64, out=z64)
        depth = np.empty(zbuf.shape, np.float32)
        np.copyto(depth, z64[::-1], casting="same_kind")  # rounds like astype(float32)
        np.copyto(depth, np.float32(0.0), where=~(depth < self._far_m * 0.999))
        return depth

    def _mask(self, out: np.ndarray | None) -> np.ndarray:
        """Tool-visible mask (HxW uint8, image row order) of the segmentation read into self._ids."""
        lut = self._tool_lut()
        if self._scene.ngeom < 255:  # ids fit in the red channel: one 256-entry table (ids >= len(lut): 0)
            lut8 = np.zeros(256, np.uint8)
            lut8[: len(lut)] = lut
            if out is None:
                out = np.empty((self.height, self.width), np.uint8)
            return np.take(lut8, self._ids[::-1, :, 0], out=out, mode="clip")
        seg = np.flipud(self._segids(self._ids))
        mask = lut[np.clip(seg, 0, len(lut) - 1)].view(np.uint8)
        if out is None:
            return np.ascontiguousarray(mask)
        np.copyto(out, mask)
        return out

    def render(
        self, data: mujoco.MjData, rgb_out: np.ndarray | None = None, mask_out: np.ndarray | None = None
    ) -> Frame:
        """All passes for the current state of `data` (call mj_forward / mj_step first).

        rgb_out (HxWx3 uint8) and mask_out (HxW uint8), when given, receive the RGB image and the mask (the
        Frame then refers to them), sparing a copy.
        """
        self._gl.make_current()
        self._update(data, self._opt_full, segment=False)
        mujoco.mjr_render(self._rect, self._scene, self._con)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._con)
        if rgb_out is None:
            rgb = self._rgb[::-1].copy()
        else:
            np.copyto(rgb_out, self._rgb[::-1])
            rgb = rgb_out

        self._update(data, self._opt_full, segment=True)
        mujoco.mjr_render(self._rect, self._scene, self._con)
        mujoco.mjr_readPixels(self._ids, self._zbuf, self._rect, self._con)
        mask = self._mask(mask_out)
        depth = self._linear_depth(self._zbuf)

        self._update(data, self._opt_tool, segment=True)
        mujoco.mjr_render(self._rect_alone, self._scene, self._con)
        mujoco.mjr_readPixels(self._ids_alone, None, self._rect_alone, self._con)
        ids = self._ids_alone
        mask_alone = np.flipud((ids[..., 0] | ids[..., 1] | ids[..., 2]) != 0).copy()
        if self._half:  # visible at half resolution: a 2x2 block counts when most of it shows the tool
            blocks = mask[0::2, 0::2] + mask[0::2, 1::2]  # uint8 0/1 values: at most 4
            blocks += mask[1::2, 0::2]
            blocks += mask[1::2, 1::2]
            mask_vis = blocks >= 2
        else:
            mask_vis = mask.view(bool)
        n_alone = int(np.count_nonzero(mask_alone))
        visible = float(np.count_nonzero(mask_vis & mask_alone)) / n_alone if n_alone > 0 else 0.0
        visible = min(visible, 1.0)
        return Frame(rgb, depth, mask, mask_alone, visible)

    def render_depth(self, data: mujoco.MjData) -> np.ndarray:
        """Clean depth only (HxW float32, m, 0 = no surface) of the full scene."""
        self._gl.make_current()
        self._update(data, self._opt_full, segment=True)
        mujoco.mjr_render(self._rect, self._scene, self._con)
        mujoco.mjr_readPixels(self._ids, self._zbuf, self._rect, self._con)
        return self._linear_depth(self._zbuf)

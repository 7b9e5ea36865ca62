"""Hypothesis rendering: the object alone at a pose hypothesis, straight into a crop window (MuJoCo).

A MuJoCo scene holds only the tool's visual meshes (one per face colour, and a mesh file's UV textures as
MuJoCo textures sampled at the mesh's texture coordinates: `objects.mjspec.add_to_spec`) on a mocap body,
and a camera at the world origin whose axes are OpenCV's (x right, y down, looking along +z), so the world
frame IS the OpenCV camera frame and `T_cam_obj` is the body pose. Each render sets the camera's
intrinsics to the crop's K_crop (MuJoCo's `cam_intrinsic` with `cam_sensorsize` = the crop size in pixels, so
lengths are pixels): one `mjr_render` gives RGB and depth together. Works with MUJOCO_GL=egl (CPU llvmpipe or
a GPU) and osmesa.

Pixel convention (kinefuse.geometry.camera): integer (u, v) is a pixel centre. MuJoCo's principal offset is
measured from the sensor centre, +x to the left and +y up in image pixels: p = ((S-1)/2 - cx, (S-1)/2 - cy).
"""

from __future__ import annotations

import os
import sys

import numpy as np

from kinefuse.errors import InputError

__all__ = ["HypothesisRenderer", "get_renderer", "clear_renderers"]

CAMERA = "hypothesis_cam"
BODY = "hypothesis_object"
EXTENT_M = 1.0  # model extent; the clip planes below are fractions of it
ZNEAR_M = 0.01  # (m) near clip plane
ZFAR_M = 20.0  # (m) far clip plane
HEADLIGHT_AMBIENT = (0.35, 0.35, 0.35)
HEADLIGHT_DIFFUSE = (0.65, 0.65, 0.65)
HEADLIGHT_SPECULAR = (0.1, 0.1, 0.1)


def _build_model(tool, size_px: int):
    import mujoco

    from kinefuse.objects.mjspec import add_to_spec

    spec = mujoco.MjSpec()
    spec.modelname = f"hypothesis_{tool.name}"
    spec.visual.global_.offwidth = size_px
    spec.visual.global_.offheight = size_px
    spec.visual.headlight.ambient = HEADLIGHT_AMBIENT
    spec.visual.headlight.diffuse = HEADLIGHT_DIFFUSE
    spec.visual.headlight.specular = HEADLIGHT_SPECULAR
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0  # no MSAA: depth (and the mask) must be exact per pixel centre
    # Camera at the origin, rotated 180 deg about x: MuJoCo camera (x right, y up, looking along -z) axes are
    # then world (x, -y, -z), i.e. the world frame is the OpenCV camera frame.
    cam = spec.worldbody.add_camera(name=CAMERA, pos=[0.0, 0.0, 0.0], quat=[0.0, 1.0, 0.0, 0.0])
    cam.sensor_size = [float(size_px), float(size_px)]
    cam.resolution = [size_px, size_px]
    cam.intrinsic = [float(size_px), float(size_px), 0.0, 0.0]
    body = spec.worldbody.add_body(name=BODY, mocap=True)
    if not add_to_spec(spec, body, tool, prefix="hyp_", collision=False):
        raise InputError(f"tool {tool.name!r}: no visual mesh to render")
    model = spec.compile()
    model.stat.extent = EXTENT_M
    model.vis.map.znear = ZNEAR_M / EXTENT_M
    model.vis.map.zfar = ZFAR_M / EXTENT_M
    return model


class HypothesisRenderer:
    """Renders one tool at pose hypotheses into crop windows: RGB uint8 and metric z-depth.

    One instance owns a GL context; it is not thread-safe and must be used in the process that created it
    (`get_renderer` keeps one per process, tool and size). With EGL, a process forked after its parent
    rendered cannot render (it raises RuntimeError rather than hang): use "spawn" workers.
    """

    def __init__(self, tool, size_px: int) -> None:
        import mujoco

        if isinstance(size_px, bool) or not isinstance(size_px, int | np.integer) or size_px <= 0:
            raise InputError(f"crop_px: expected a positive int, got {size_px!r}")
        if _EGL_INHERITED:
            raise RuntimeError(
                "HypothesisRenderer: this process was forked after its parent initialised EGL, which cannot "
                "render in a forked child; start workers with the 'spawn' method (e.g. DataLoader "
                "multiprocessing_context='spawn') or render only in the workers"
            )
        self.tool, self.size_px = tool, int(size_px)
        self.model = _build_model(tool, self.size_px)
        self.data = mujoco.MjData(self.model)
        self._cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA)
        self._gl = mujoco.GLContext(self.size_px, self.size_px)
        self._gl.make_current()
        self._ctx = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._ctx)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(self.model, maxgeom=max(16, self.model.ngeom + 4))
        self._opt = mujoco.MjvOption()
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = self._cam_id
        self._rect = mujoco.MjrRect(0, 0, self.size_px, self.size_px)
        self._rgb = np.empty((self.size_px, self.size_px, 3), dtype=np.uint8)
        self._depth = np.empty((self.size_px, self.size_px), dtype=np.float32)
        self._pid = os.getpid()
        # Reverse-Z depth buffer (MuJoCo >= 3.3) -> metric depth: z = d / (raw + c); raw 0 = far = background.
        near, far = np.float32(ZNEAR_M), np.float32(ZFAR_M)
        c = -(far + near) / (far - near)
        d = -(np.float32(2) * far * near) / (far - near)
        self._c, self._d = float(np.float32(-0.5) * c - np.float32(0.5)), float(np.float32(-0.5) * d)

    def close(self) -> None:
        if getattr(self, "_ctx", None) is not None and os.getpid() == self._pid:
            self._gl.make_current()
            self._ctx.free()
            self._gl.free()
        self._ctx = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: GL may already be gone
            pass

    def render(self, K_crop, T_cam_obj) -> tuple[np.ndarray, np.ndarray]:
        """Render the tool at each pose with each crop intrinsics.

        Args:
            K_crop: B,3,3 (or 3,3) crop intrinsics, px, for a size_px x size_px crop.
            T_cam_obj: B,4,4 (or 4,4) hypotheses, OpenCV camera frame, m.

        Returns:
            (rgb B,S,S,3 uint8, depth B,S,S float32 m with 0 where the object is not).
        """
        import mujoco

        if self._ctx is None or os.getpid() != self._pid:
            raise RuntimeError("HypothesisRenderer: closed, or used in another process than its creator")
        K = np.asarray(K_crop, dtype=np.float64).reshape(-1, 3, 3)
        T = np.asarray(T_cam_obj, dtype=np.float64).reshape(-1, 4, 4)
        if len(K) == 1 and len(T) > 1:
            K = np.broadcast_to(K, T.shape[:1] + (3, 3))
        if len(K) != len(T):
            raise InputError(f"K_crop ({len(K)}) and T_cam_obj ({len(T)}): batch sizes differ")
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(T))):
            raise InputError("K_crop / T_cam_obj: contain NaN or inf")
        S = self.size_px
        n = len(T)
        rgb = np.empty((n, S, S, 3), dtype=np.uint8)
        depth = np.empty((n, S, S), dtype=np.float32)
        m, d = self.model, self.data
        quat = np.empty(4)
        self._gl.make_current()
        for i in range(n):
            k = K[i]
            m.cam_intrinsic[self._cam_id] = (k[0, 0], k[1, 1], (S - 1) / 2 - k[0, 2], (S - 1) / 2 - k[1, 2])
            d.mocap_pos[0] = T[i, :3, 3]
            mujoco.mju_mat2Quat(quat, np.ascontiguousarray(T[i, :3, :3]).ravel())
            d.mocap_quat[0] = quat
            mujoco.mj_kinematics(m, d)
            mujoco.mj_camlight(m, d)
            mujoco.mjv_updateScene(
                m, d, self._opt, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL.value, self._scene
            )
            mujoco.mjr_render(self._rect, self._scene, self._ctx)
            mujoco.mjr_readPixels(self._rgb, self._depth, self._rect, self._ctx)
            rgb[i] = self._rgb[::-1]
            raw = self._depth[::-1]
            with np.errstate(divide="ignore"):
                z = self._d / (raw.astype(np.float64) + self._c)
            depth[i] = np.where(raw > 0, z, 0.0)
        return rgb, depth


_RENDERERS: dict[tuple, HypothesisRenderer] = {}
_EGL_INHERITED = False  # set in a forked child whose parent had initialised EGL


def _after_fork_in_child() -> None:
    # An EGL display initialised before fork() is unusable in the child: creating a context there hangs
    # (Mesa's driver threads are not forked). Remember it so that the child fails loudly instead.
    global _EGL_INHERITED
    egl = sys.modules.get("mujoco.egl")
    _EGL_INHERITED = egl is not None and getattr(egl, "EGL_DISPLAY", None) is not None


os.register_at_fork(after_in_child=_after_fork_in_child)


def get_renderer(tool, size_px: int) -> HypothesisRenderer:
    """The cached renderer for (this process, tool, size); built on first use."""
    key = (os.getpid(), id(tool), tool.name, int(size_px))
    r = _RENDERERS.get(key)
    if r is None:
        r = _RENDERERS[key] = HypothesisRenderer(tool, int(size_px))
    return r


def clear_renderers() -> None:
    """Close and forget every cached renderer of this process."""
    for key in [k for k in _RENDERERS if k[0] == os.getpid()]:
        _RENDERERS.pop(key).close()

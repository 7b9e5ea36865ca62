"""KineFuse: visuo-haptic 6D pose tracking of tools held by multi-fingered hands."""

import os as _os

# MuJoCo picks its OpenGL backend when it is first imported. KineFuse renders off-screen, so default to EGL;
# set MUJOCO_GL=osmesa (software) or glfw (a window) before importing to choose another.
_os.environ.setdefault("MUJOCO_GL", "egl")
_os.environ.setdefault("PYOPENGL_PLATFORM", _os.environ["MUJOCO_GL"])

__version__ = "0.1.0"


def pretrained(name: str):
    """The run folder of a shipped checkpoint (e.g. "kinefuse-cpu"), for `Tracker.from_run`."""
    from kinefuse.track.pretrained import pretrained as _pretrained

    return _pretrained(name)


def __getattr__(name: str):
    if name in (
        "Tracker",
        "TrackerConfig",
        "HapticRecord",
    ):  # `kinefuse.Tracker` without importing torch at package import
        import kinefuse.track as _track

        return getattr(_track, name)
    raise AttributeError(f"module 'kinefuse' has no attribute {name!r}")

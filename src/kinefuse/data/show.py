"""`show_episode`: a contact sheet (PNG) or a video (MP4) of one episode, with the tool's pose axes drawn.

The axes are the tool frame's x (red), y (green) and z (blue, the long axis) of length AXIS_LENGTH_M,
projected with K and T_cam_obj (kinefuse.geometry.camera.project). The PNG also shows depth, the tool mask and
the haptic traces of the whole episode (joint angles, contact raster, F/T force norms).
"""

from __future__ import annotations

import io as _bytes_io
import json
import os
from pathlib import Path

import cv2
import numpy as np

from kinefuse import fileio
from kinefuse import schema as S
from kinefuse.data import io
from kinefuse.errors import InputError
from kinefuse.geometry.camera import project

AXIS_LENGTH_M = 0.04  # (m) length of the drawn tool axes
AXIS_COLOURS_RGB = ((230, 40, 40), (40, 200, 40), (40, 90, 255))  # x, y, z


AXIS_LEN_M = 0.03  # (m) length of the drawn object axes
COLOURS = {"truth": (255, 255, 255), "vonly": (255, 80, 80), "kinefuse": (60, 220, 60)}


def draw_pose(
    img: np.ndarray, K: np.ndarray, T_cam_obj: np.ndarray, tool, colour, thickness: int = 1
) -> None:
    """Draw the tool's silhouette contour and its x/y/z axes at T_cam_obj onto img (HxWx3 uint8, in place)."""
    mesh = tool.mesh
    v = np.asarray(mesh.vertices) @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3]
    if np.any(v[:, 2] <= 1e-3):
        return
    uv = np.asarray(project(K, v))
    sil = np.zeros(img.shape[:2], np.uint8)
    tris = np.round(uv[np.asarray(mesh.faces)] * 4).astype(np.int32)  # 2 bits of sub-pixel precision
    cv2.fillPoly(sil, list(tris), 1, lineType=cv2.LINE_8, shift=2)
    contours, _ = cv2.findContours(sil, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(img, contours, -1, colour, thickness, cv2.LINE_AA)
    axes = np.array([[0, 0, 0], [AXIS_LEN_M, 0, 0], [0, AXIS_LEN_M, 0], [0, 0, AXIS_LEN_M]])
    a = np.asarray(project(K, axes @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3]))
    o = tuple(int(x) for x in np.round(a[0]))
    for k, c in zip(range(1, 4), ((0, 0, 255), (0, 255, 0), (255, 0, 0)), strict=True):
        cv2.line(
            img,
            o,
            tuple(int(x) for x in np.round(a[k])),
            c if colour != COLOURS["truth"] else colour,
            1,
            cv2.LINE_AA,
        )


def resolve_episode(root: str | os.PathLike, episode: str | int | None, verify: bool = True) -> Path:
    """The episode file for `episode` in dataset folder `root`.

    `episode` is a position in the manifest's episode list (int or digits), an episode id ("test_00002") or a
    file name; `root` may also be an episode file itself (then `episode` must be None or 0). With `verify`,
    the file's sha256 is checked against the manifest (a corrupt or modified file is refused).
    """
    root = Path(root)
    if root.is_file():
        if episode not in (None, 0, "0"):
            raise InputError(f"--episode: {root} is a single episode file; leave --episode out")
        return root
    manifest = io.read_manifest(root)
    eps = manifest["episodes"]
    if episode is None:
        raise InputError("--episode: required for a dataset folder")
    key = str(episode)
    if key.lstrip("-").isdigit():
        k = int(key)
        if not 0 <= k < len(eps):
            raise InputError(f"--episode: {k} out of range (the dataset has {len(eps)} episodes)")
        entry = eps[k]
    else:
        entry = next((e for e in eps if key in (e["file"], e.get("episode_id"), Path(e["file"]).stem)), None)
        if entry is None:
            raise InputError(f"--episode: no episode {key!r} in {root}")
    io.check_episode_files(root, [entry], checksums=verify)
    return root / entry["file"]


def _checked_lowdim(r: io.EpisodeReader) -> dict[str, np.ndarray]:
    """The reader's small per-frame arrays, validated against the schema (an episode file given without a
    manifest has no checksum, so what is drawn is checked instead)."""
    low = r.lowdim()
    dims: dict[str, int] = {}
    for key, a in {**low, S.K: r.K, S.T_CAM_PALM: r.T_cam_palm}.items():
        S.validate_array(key, a, dims, str(r.path))
    return low


def _checked_image(r: io.EpisodeReader, key: str, t: int) -> np.ndarray:
    a = r.image(key, t)
    S.validate_array(key, a[None], {"T": 1, "H": r.height, "W": r.width}, f"{r.path} frame {t}")
    return a


def axes_pixels(K: np.ndarray, T_cam_obj: np.ndarray, length_m: float = AXIS_LENGTH_M) -> np.ndarray | None:
    """(4, 2) pixels of the tool origin and its x, y, z axis ends; None if any point is behind the camera."""
    from kinefuse.geometry.camera import project

    pts_obj = np.vstack([np.zeros(3), np.eye(3) * length_m])  # 4, 3
    pts_cam = pts_obj @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3]
    if np.any(pts_cam[:, 2] <= 1e-6):
        return None
    return np.asarray(project(K, pts_cam))


def _draw_axes_cv(rgb: np.ndarray, K: np.ndarray, T_cam_obj: np.ndarray) -> np.ndarray:
    import cv2

    img = np.ascontiguousarray(rgb).copy()
    uv = axes_pixels(K, T_cam_obj)
    if uv is None:
        return img
    thick = max(1, round(img.shape[0] / 240))
    o = tuple(int(round(x)) for x in uv[0])
    for i, colour in enumerate(AXIS_COLOURS_RGB):
        cv2.line(img, o, tuple(int(round(x)) for x in uv[i + 1]), colour, thick, cv2.LINE_AA)
    return img


def contact_sheet(path: Path, out: Path, n_frames: int = 4) -> None:
    """Write a PNG contact sheet of episode file `path` to `out` (atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.gridspec import GridSpec

    with io.EpisodeReader(path) as r:
        T = r.n_frames
        ts = np.unique(np.linspace(0, T - 1, min(n_frames, T)).round().astype(int))
        K, low, attrs = r.K, _checked_lowdim(r), r.attrs
        imgs = [tuple([t] + [_checked_image(r, k, t) for k in (S.RGB, S.DEPTH, S.MASK)]) for t in ts]
    n = len(imgs)
    fig = plt.figure(figsize=(4 * n, 13), dpi=80)
    gs = GridSpec(6, n, figure=fig, height_ratios=[1, 1, 1, 0.8, 0.8, 0.8])
    valid = (
        np.concatenate([d[d > 0] for _, _, d, _ in imgs]) if any((d > 0).any() for *_, d, _ in imgs) else None
    )
    dmin, dmax = (np.percentile(valid, 1), np.percentile(valid, 99)) if valid is not None else (0.0, 1.0)
    for c, (t, rgb, depth, mask) in enumerate(imgs):
        ax = fig.add_subplot(gs[0, c])
        ax.imshow(_draw_axes_cv(rgb, K, low[S.T_CAM_OBJ][t]))
        ax.set_title(f"frame {t}  visible {low[S.VISIBLE_FRACTION][t]:.2f}", fontsize=9)
        ax = fig.add_subplot(gs[1, c])
        ax.imshow(np.ma.masked_where(depth <= 0, depth), cmap="turbo", vmin=dmin, vmax=dmax)
        ax.set_title("depth (m, holes white)" if c == 0 else "", fontsize=9)
        ax = fig.add_subplot(gs[2, c])
        ax.imshow(mask, cmap="gray", vmin=0, vmax=1)
        ax.set_title("tool mask" if c == 0 else "", fontsize=9)
    for ax in fig.axes:
        ax.set_xticks([])
        ax.set_yticks([])
    time_s = low[S.TIMESTAMPS]
    ax = fig.add_subplot(gs[3, :])
    ax.plot(time_s, np.degrees(low[S.JOINT_POS]), lw=0.8)
    ax.set_ylabel("joint angle (deg)")
    ax = fig.add_subplot(gs[4, :])
    J = low[S.CONTACT].shape[1]
    ax.imshow(
        low[S.CONTACT].T,
        aspect="auto",
        interpolation="nearest",
        cmap="Greys",
        vmin=0,
        vmax=1,
        extent=(time_s[0], time_s[-1] if T > 1 else time_s[0] + 1, J - 0.5, -0.5),
    )
    ax.set_ylabel("contact (joint)")
    ax = fig.add_subplot(gs[5, :])
    ft = low[S.FT_AVAILABLE].astype(bool).any(axis=0)
    norms = np.linalg.norm(low[S.FORCE], axis=-1)
    names = json.loads(attrs.get(S.ATTR_JOINT_NAMES, "[]"))
    for j in np.flatnonzero(ft):
        ax.plot(time_s, norms[:, j], lw=0.9, label=names[j] if j < len(names) else f"joint {j}")
    if ft.any():
        ax.legend(fontsize=7, ncol=min(8, int(ft.sum())), loc="upper right")
    ax.set_ylabel("|force| (N)")
    ax.set_xlabel("time (s)")
    for ax in fig.axes[-3:]:
        ax.set_xlim(time_s[0], time_s[-1] if T > 1 else time_s[0] + 1)
    occ = "occluded" if S.is_occluded(attrs) else "clean"
    fig.suptitle(
        f"{path.name}: {attrs[S.ATTR_OBJECT_NAME]}, {occ}, seed {attrs[S.ATTR_SEED]}, {T} frames, "
        f"dropped {attrs[S.ATTR_DROPPED]}",
        fontsize=11,
    )
    fig.tight_layout()
    buf = _bytes_io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    fileio.atomic_write_bytes(out, buf.getvalue())


def video(path: Path, out: Path) -> None:
    """Write an MP4 (OpenCV mp4v) of the RGB frames of episode file `path`, with the pose axes, to `out`."""
    import cv2

    with io.EpisodeReader(path) as r, fileio.atomic_output(out) as tmp:
        K, low = r.K, _checked_lowdim(r)
        fps = float(r.attrs[S.ATTR_FPS])
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (r.width, r.height))
        if not writer.isOpened():
            raise InputError(f"--out {out}: OpenCV cannot open an mp4v video writer here")
        try:
            for t in range(r.n_frames):
                img = _draw_axes_cv(r.image(S.RGB, t), K, low[S.T_CAM_OBJ][t])
                writer.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        finally:
            writer.release()


def show_episode(
    root: str | os.PathLike, episode: str | int | None, out: str | os.PathLike, n_frames: int = 4
):
    """Contact sheet (out ending .png) or video (.mp4) of one episode of a dataset; returns the output path.

    Raises:
        InputError: unknown episode, an output that is neither .png nor .mp4, or a missing output folder.
    """
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".png", ".mp4"):
        raise InputError(f"--out {out}: must end with .png (contact sheet) or .mp4 (video)")
    if not out.parent.is_dir():
        raise InputError(f"--out {out}: folder {out.parent} does not exist")
    if not isinstance(n_frames, int) or n_frames < 1:
        raise InputError(f"--frames: must be an integer >= 1, got {n_frames!r}")
    path = resolve_episode(root, episode)
    if suffix == ".png":
        contact_sheet(path, out, n_frames)
    else:
        video(path, out)
    return out

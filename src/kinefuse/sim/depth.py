"""Depth sensor model: turns clean metric depth into D435i-like depth (noise, holes, range limits).

Constants (sim/constants.py, documented in docs/simulation.md):
- valid range [DEPTH_MIN_M, DEPTH_MAX_M]; outside (and background) -> 0 = invalid;
- noise std sigma(z) = k z^2 with k = DEPTH_NOISE_STD_AT_0_3M / 0.3^2 (1.5 mm at 0.3 m), then the depth is
  rounded to DEPTH_QUANTUM_M;
- grazing-angle holes: the surface normal is estimated from the depth gradient (back-projected points); a
  pixel whose view-ray/normal angle is above DEPTH_GRAZING_START_DEG becomes a hole with a probability rising
  linearly to 1 at DEPTH_GRAZING_FULL_DEG;
- edge holes: pixels next to a depth jump > DEPTH_EDGE_JUMP_M or to an invalid pixel (dilated by 1 px) are
  holes with probability DEPTH_EDGE_DROP_PROB;
- speckle: any pixel is a hole with probability DEPTH_SPECKLE_PROB. The random draws have fixed shapes and
  order, so the same generator state gives bitwise the same output.
"""

from __future__ import annotations

import functools

import numpy as np

from kinefuse.errors import InputError
from kinefuse.sim import constants as C

NOISE_K_PER_M = C.DEPTH_NOISE_STD_AT_0_3M / 0.3**2  # (1/m) sigma(z) = k z^2


def depth_noise_std_m(depth_m: np.ndarray | float) -> np.ndarray | float:
    """Noise standard deviation, m, at depth `depth_m` (m): k z^2 (D435i-like, 1.5 mm at 0.3 m)."""
    return NOISE_K_PER_M * np.square(depth_m)


def _check(depth_m: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    depth_m = np.asarray(depth_m, dtype=np.float32)
    K = np.asarray(K, dtype=np.float64)
    if depth_m.ndim != 2 or min(depth_m.shape) < 2:
        raise InputError(f"depth_m: expected an HxW image with H, W >= 2, got shape {depth_m.shape}")
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(f"K: expected finite 3x3 intrinsics with fx, fy > 0, got shape {K.shape}")
    return depth_m, K


def _shift_or(a: np.ndarray) -> np.ndarray:
    """3x3 binary dilation of a bool image (pixels outside count as False)."""
    out = a.copy()
    out[1:, :] |= a[:-1, :]
    out[:-1, :] |= a[1:, :]
    tmp = out.copy()
    out[:, 1:] |= tmp[:, :-1]
    out[:, :-1] |= tmp[:, 1:]
    return out


@functools.lru_cache(maxsize=8)
def _ray_terms(H: int, W: int, fx: float, fy: float, cx: float, cy: float):
    """Per-pixel ray terms of `_incidence_cos` for one image size and K (read-only float32 arrays): x (1, W),
    y (H, 1) and the ray norm |r| = sqrt(x^2 + y^2 + 1) (H, W). They depend on K only, so one episode
    computes them once."""
    fx, fy, cx, cy = (np.float32(v) for v in (fx, fy, cx, cy))
    x = ((np.arange(W, dtype=np.float32) - cx) / fx)[None, :]
    y = ((np.arange(H, dtype=np.float32) - cy) / fy)[:, None]
    r_norm = np.sqrt(x * x + y * y + np.float32(1.0))
    for a in (x, y, r_norm):
        a.flags.writeable = False
    return x, y, r_norm


def _incidence_cos(z: np.ndarray, K: np.ndarray) -> np.ndarray:
    """cos of the view-ray/normal angle (HxW float32); 1 where not estimable (see grazing_angle_deg).

    The float32 operations are those of the closed form in grazing_angle_deg, in a fixed order, evaluated in
    place (few temporaries) with the K-only terms cached: the result is bitwise that of the plain expression
    `cos = (a b) / (|n| |r|)`, n = (z_u b, a z_v, n_x x + n_y y + a b), a = z / fx, b = z / fy.
    """
    H, W = z.shape
    x, y, r_norm = _ray_terms(H, W, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))
    fx, fy = np.float32(K[0, 0]), np.float32(K[1, 1])
    valid = z > 0
    ok = np.zeros((H, W), bool)
    core = ok[1:-1, 1:-1]
    np.logical_and(valid[1:-1, 1:-1], valid[:-2, 1:-1], out=core)
    core &= valid[2:, 1:-1]
    core &= valid[1:-1, :-2]
    core &= valid[1:-1, 2:]
    half = np.float32(0.5)
    nx = np.zeros_like(z)  # z_u, then n_x = z_u b
    ny = np.zeros_like(z)  # z_v, then n_y = a z_v
    np.subtract(z[:, 2:], z[:, :-2], out=nx[:, 1:-1])
    nx[:, 1:-1] *= half
    np.subtract(z[2:, :], z[:-2, :], out=ny[1:-1, :])
    ny[1:-1, :] *= half
    a = z / fx
    b = z / fy
    nx *= b
    ny *= a
    ab = a * b
    nz = np.multiply(nx, x, out=a)  # a is not needed any more
    tmp = np.multiply(ny, y, out=b)
    nz += tmp
    nz += ab
    n2 = np.multiply(nx, nx, out=nx)
    np.multiply(ny, ny, out=tmp)
    n2 += tmp
    np.multiply(nz, nz, out=tmp)
    n2 += tmp
    n_norm = np.sqrt(n2, out=n2)
    ok &= n_norm > 0
    den = np.multiply(n_norm, r_norm, out=n_norm)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.divide(ab, den, out=ab)
    np.copyto(cos, np.float32(1.0), where=~ok)
    return np.clip(cos, np.float32(0.0), np.float32(1.0), out=cos)


def grazing_angle_deg(depth_m: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Angle (HxW float32, degrees) between each pixel's view ray and the surface normal from the depth
    gradient.

    With the back-projected point P = z r, r = ((u - cx) / fx, (v - cy) / fy, 1), the tangents are
    P_u = z_u r + (z / fx) e_x and P_v = z_v r + (z / fy) e_y (central differences z_u, z_v), so the normal is
    n = P_u x P_v = (-z_u z / fy, -z_v z / fx, z_u z x / fy + z_v z y / fx + z^2 / (fx fy)) and
    n . r = z^2 / (fx fy) in closed form. Pixels without valid 4-neighbours (edges, borders) get 0 (edges
    are handled separately).

    Args:
        depth_m: HxW depth, m (0 = invalid).
        K: 3x3 intrinsics, px (OpenCV, integer = pixel centre; no skew).
    """
    z, K = _check(depth_m, K)
    return np.degrees(np.arccos(_incidence_cos(z, K))).astype(np.float32)


def depth_edges(depth_m: np.ndarray) -> np.ndarray:
    """HxW bool: valid pixels within 1 px (3x3) of a depth jump > DEPTH_EDGE_JUMP_M or of an invalid pixel."""
    z = np.asarray(depth_m, dtype=np.float32)
    valid = z > 0
    edge = ~valid
    H, W = z.shape
    buf = np.empty(max(H * (W - 1), (H - 1) * W), np.float32)
    jump = np.empty(buf.shape, bool)
    # |z[:, 1:] - z[:, :-1]| > jump, then the same down the columns (the threshold is compared as float32)
    for a, b, lo, hi in (
        (z[:, 1:], z[:, :-1], (slice(None), slice(1, None)), (slice(None), slice(None, -1))),
        (z[1:, :], z[:-1, :], (slice(1, None), slice(None)), (slice(None, -1), slice(None))),
    ):
        d = buf[: a.size].reshape(a.shape)
        np.subtract(a, b, out=d)
        np.abs(d, out=d)
        j = np.greater(d, C.DEPTH_EDGE_JUMP_M, out=jump[: a.size].reshape(a.shape))
        edge[lo] |= j
        edge[hi] |= j
    return _shift_or(edge) & valid


def apply_depth_model(depth_m: np.ndarray, K: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """D435i-like sensor depth from clean metric depth.

    Args:
        depth_m: HxW clean depth (z along the optical axis), m; 0 = no surface.
        K: 3x3 intrinsics, px.
        rng: numpy Generator; one uniform and one normal HxW float32 array are drawn, in this order.

    Returns:
        HxW float32 depth, m, 0 = invalid.
    """
    z, K = _check(depth_m, K)
    if not np.all(np.isfinite(z)) or np.any(z < 0):
        raise InputError("depth_m: must be finite and >= 0 (0 = no surface)")
    shape = z.shape
    u = rng.random(shape, dtype=np.float32)
    noise = rng.standard_normal(shape, dtype=np.float32)

    in_range = (z >= C.DEPTH_MIN_M) & (z <= C.DEPTH_MAX_M)
    z_in = np.where(in_range, z, np.float32(0.0))
    # hole probability per pixel: max(grazing ramp, edge probability, speckle), tested against one uniform
    p_hole = np.where(depth_edges(z_in), np.float32(C.DEPTH_EDGE_DROP_PROB), np.float32(C.DEPTH_SPECKLE_PROB))
    cos = _incidence_cos(z_in, K)
    steep = cos < np.float32(np.cos(np.radians(C.DEPTH_GRAZING_START_DEG)))
    if steep.any():
        ang = np.degrees(np.arccos(cos[steep]))
        ramp = (ang - C.DEPTH_GRAZING_START_DEG) / (C.DEPTH_GRAZING_FULL_DEG - C.DEPTH_GRAZING_START_DEG)
        p_hole[steep] = np.maximum(p_hole[steep], np.clip(ramp, 0.0, 1.0))
    holes = u < p_hole
    # z + noise * (k z z), rounded to the depth quantum; in place, the same float32 operations
    z_noisy = np.multiply(np.float32(NOISE_K_PER_M), z)
    z_noisy *= z
    z_noisy *= noise
    z_noisy += z
    q = np.float32(C.DEPTH_QUANTUM_M)
    z_noisy /= q
    np.round(z_noisy, out=z_noisy)
    z_noisy *= q
    keep = in_range & ~holes
    keep &= z_noisy > 0
    np.copyto(z_noisy, np.float32(0.0), where=~keep)
    return z_noisy

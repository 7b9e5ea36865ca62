"""Procedurally varied tools: a seeded family of tools lofted as the built-ins (`objects/loft.py`).

`make_variant(seed)` draws one tool from the family, deterministically from the seed; its name is
`variant:SEED`, the name `generate --objects` and every other tool argument accept. Two kinds:

- a *stick* (pencil, marker, pen, chisel-like): one body 9-19 cm long and 7-18 mm across, round or a
  regular polygon with 3-8 sides, an optional posted cap at the back 3-15 % wider than the body, and a tip
  that is a sharp cone, a blunt (truncated) cone, a dome, or a nib (a shoulder cone stepping in to a thin
  conical nib);
- a *handled* tool (screwdriver, awl-like): a round or fluted handle 7-11 cm long and 16-30 mm across with a
  chamfered back and a tapered nose, a round shaft 4-8 mm across and 5-10 cm long, and a tip that is a flat
  blade, a sharp cone or a blunt cone.

Every size lies in the range a hand holds (the hand's guided grasp closes on tools 7-30 mm across). Colours
come from a fixed palette; unless the tool is round with uniform colour bands (symmetry "axis", drawn for a
third of the round sticks), one painted column (a flat, or a stripe on a ridge) breaks the symmetry about the
long axis, as the pencil's blue flat does (symmetry "none"). The draw uses only numpy's PCG64 generator of
`SeedSequence((VARIANT_STREAM, seed))`, so a variant is the same tool on every machine; a change to this
module that changes a variant is caught where a recorded variant is loaded (its mesh digest is recorded).
"""

from __future__ import annotations

import re

import numpy as np

from kinefuse.errors import InputError
from kinefuse.objects.catalog import finish_tool
from kinefuse.objects.loft import LoftBuilder, regular_polygon_radius
from kinefuse.objects.tool import Tool

VARIANT_PREFIX = "variant:"
VARIANT_STREAM = 0x7F001  # the variants' own random stream
MAX_VARIANT_SEED = 2**31 - 1
_NAME = re.compile(r"variant:(0|[1-9][0-9]*)")

#: the ranges a variant is drawn from (m); every draw is uniform in its range
STICK_LENGTH = (0.09, 0.19)
STICK_DIAMETER = (0.007, 0.018)  # across the corners of a polygon
HANDLE_LENGTH = (0.07, 0.11)
HANDLE_DIAMETER = (0.016, 0.030)
SHAFT_LENGTH = (0.05, 0.10)
SHAFT_DIAMETER = (0.004, 0.008)
POLYGON_SIDES = (3, 4, 5, 6, 8)
STICK_TIPS = ("cone", "blunt", "dome", "nib")
HANDLED_TIPS = ("blade", "cone", "blunt")

PALETTE = (
    (240, 190, 20, 255),  # yellow
    (30, 80, 210, 255),  # blue
    (200, 30, 30, 255),  # red
    (40, 150, 60, 255),  # green
    (235, 130, 30, 255),  # orange
    (120, 60, 170, 255),  # purple
    (235, 235, 230, 255),  # white
    (25, 25, 25, 255),  # black
    (215, 170, 120, 255),  # wood
)
STEEL = (150, 155, 165, 255)
GRAPHITE = (45, 45, 50, 255)


def is_variant_name(spec) -> bool:
    """Whether `spec` names a variant: "variant:N" with N a non-negative integer (no sign, no leading 0)."""
    return isinstance(spec, str) and _NAME.fullmatch(spec) is not None


def variant_seed(name: str) -> int:
    """The seed N of "variant:N".

    Raises:
        InputError: not a variant name, or N above MAX_VARIANT_SEED.
    """
    if not is_variant_name(name):
        raise InputError(f"tool {name!r}: a variant is named variant:N with N a non-negative integer")
    seed = int(name[len(VARIANT_PREFIX) :])
    if seed > MAX_VARIANT_SEED:
        raise InputError(f"tool {name!r}: the variant seed must be <= {MAX_VARIANT_SEED}")
    return seed


def _colors(rng: np.random.Generator, k: int) -> list[np.ndarray]:
    idx = rng.choice(len(PALETTE), size=k, replace=False)
    return [np.array(PALETTE[i], np.uint8) for i in idx]


def _painted(m: int, base: np.ndarray, accent: np.ndarray, column_lo: float, column_hi: float) -> np.ndarray:
    """(M, 4) column colours: `base`, the columns whose mid-angle lies in [lo, hi) rad painted `accent`."""
    cols = np.tile(base, (m, 1))
    mid = 2.0 * np.pi * (np.arange(m) + 0.5) / m
    cols[(mid >= column_lo) & (mid < column_hi)] = accent
    return cols


def _stick(b: LoftBuilder, rng: np.random.Generator) -> tuple[str, list[tuple[str, int, int]]]:
    """Loft a stick into `b`; returns its symmetry and parts."""
    m, theta = b.m, b.theta
    length = rng.uniform(*STICK_LENGTH)
    R = rng.uniform(*STICK_DIAMETER) / 2.0
    sides = int(rng.choice((0, 0, *POLYGON_SIDES)))  # 0: round (drawn a third of the time)
    body_rho = regular_polygon_radius(theta, sides, R) if sides else np.full(m, R)
    body_c, accent_c, end_c = _colors(rng, 3)
    symmetric = sides == 0 and rng.uniform() < 1.0 / 3.0
    if symmetric:
        body = np.tile(body_c, (m, 1))
    elif sides:  # paint one flat: the columns between two corners
        sector = 2.0 * np.pi / sides
        body = _painted(m, body_c, accent_c, sector, 2.0 * sector)
    else:  # a stripe
        w = rng.uniform(np.pi / 12, np.pi / 4)
        body = _painted(m, body_c, accent_c, 0.0, w)
    tip_kind = str(rng.choice(STICK_TIPS))
    cap = rng.uniform() < 0.4
    tip_len = {
        "cone": rng.uniform(0.08, 0.2),
        "blunt": rng.uniform(0.05, 0.12),
        "dome": 0.0,
        "nib": rng.uniform(0.08, 0.15),
    }[tip_kind] * length
    if tip_kind == "dome":
        tip_len = rng.uniform(0.6, 1.0) * R
    b.cap_colors = [end_c, GRAPHITE if tip_kind == "cone" else end_c]
    parts = []
    # the back: a chamfered end, or a posted cap wider than the body
    if cap:
        r_cap = R * rng.uniform(1.03, 1.15)
        cap_len = rng.uniform(0.15, 0.3) * length
        ch = min(0.0012, 0.2 * r_cap)
        c0 = b.ring(0.0, r_cap - ch)
        b.ring(ch, r_cap, end_c)
        c1 = b.ring(cap_len, r_cap, end_c)
        parts.append(("cap", c0, c1))
        s0 = b.ring(cap_len, body_rho, end_c)  # step in: the front edge of the cap
        z_body = cap_len
    else:
        ch = min(0.001, 0.2 * R)
        s0 = b.ring(0.0, 0.8 * body_rho)
        b.ring(ch, body_rho, end_c)
        z_body = 0.0
    z_tip = length - tip_len
    if z_tip <= z_body + 0.02:
        raise InputError("variant: the body is too short for its tip")  # cannot happen with the ranges above
    s1 = b.ring(z_tip, body_rho, body)
    parts.append(("body", s0, s1))
    if tip_kind in ("cone", "blunt"):
        end_r = 0.0 if tip_kind == "cone" else rng.uniform(0.15, 0.4) * R
        wood = _colors(rng, 1)[0] if tip_kind == "cone" else body_c
        for u in np.linspace(0.0, 1.0, 7)[1:]:  # the polygon cut by the cone, as a sharpened pencil
            r_cone = R + u * (end_r - R)
            rho = np.minimum(body_rho, r_cone) if u < 1 or end_r > 0 else 0.0
            tip = b.ring(z_tip + u * tip_len, rho, wood if u < 1 else (GRAPHITE if end_r == 0 else wood))
        parts.append(("tip", s1, tip))
    elif tip_kind == "dome":
        for a in np.linspace(0.0, np.pi / 2, 7)[1:]:
            rho = 0.0 if a >= np.pi / 2 - 1e-12 else body_rho * np.cos(a)
            tip = b.ring(z_tip + tip_len * np.sin(a), rho, body_c)
        parts.append(("tip", s1, tip))
    else:  # nib: a shoulder cone to a neck, a step in, a thin conical nib
        r_neck = R * rng.uniform(0.35, 0.6)
        r_nib = min(r_neck * rng.uniform(0.4, 0.7), 0.0035)
        shoulder = rng.uniform(0.3, 0.6) * tip_len
        neck = b.ring(z_tip + shoulder, np.minimum(body_rho, r_neck), body_c)
        parts.append(("shoulder", s1, neck))
        n0 = b.ring(z_tip + shoulder, r_nib, body_c)
        tip = b.ring(length, 0.0, accent_c)
        parts.append(("nib", n0, tip))
    return ("axis" if symmetric else "none"), parts


def _handled(b: LoftBuilder, rng: np.random.Generator) -> tuple[str, list[tuple[str, int, int]]]:
    """Loft a handled tool into `b`; returns its symmetry and parts."""
    m, theta = b.m, b.theta
    h_len = rng.uniform(*HANDLE_LENGTH)
    r_h = rng.uniform(*HANDLE_DIAMETER) / 2.0
    s_len = rng.uniform(*SHAFT_LENGTH)
    r_s = rng.uniform(*SHAFT_DIAMETER) / 2.0
    flutes = int(rng.choice((0, 4, 5, 6, 8)))
    depth = rng.uniform(0.0005, 0.0015) if flutes else 0.0
    grip = r_h - depth * 0.5 * (1.0 - np.cos(flutes * theta))
    handle_c, accent_c, end_c = _colors(rng, 3)
    handle = _painted(m, handle_c, accent_c, 0.0, rng.uniform(np.pi / 12, np.pi / 6))  # stripe: symmetry none
    b.cap_colors = [end_c, np.array(STEEL, np.uint8)]
    h0 = b.ring(0.0, 0.6 * grip)
    for dz, s in ((0.0015, 0.82), (0.0035, 0.93), (0.0065, 0.985), (0.010, 1.0)):
        h1 = b.ring(dz, s * grip, end_c if dz <= 0.0015 else handle)
    nose_r = max(r_s * 1.6, r_h * rng.uniform(0.45, 0.7))
    n0 = b.ring(h_len - 0.015, grip, handle)
    for zz, w in ((h_len - 0.010, 0.45), (h_len - 0.005, 0.8)):
        b.ring(zz, (1 - w) * grip + w * nose_r, handle_c)
    n1 = b.ring(h_len, nose_r, end_c)
    parts = [("handle_back", h0, h1), ("handle", h1, n0), ("handle_nose", n0, n1)]
    tip_kind = str(rng.choice(HANDLED_TIPS))
    length = h_len + s_len
    tip_len = rng.uniform(0.08, 0.2) * s_len
    z_tip = length - tip_len
    sh0 = b.ring(h_len, r_s, end_c)  # step in: the front face of the handle
    sh1 = b.ring(z_tip, r_s, STEEL)
    parts.append(("shaft", sh0, sh1))
    c, s = np.cos(theta), np.sin(theta)
    if tip_kind == "blade":
        half_w = r_s * rng.uniform(1.0, 1.4)
        half_t = rng.uniform(0.0003, 0.0006)
        for u in (0.3, 0.6, 0.85, 1.0):
            a_x = r_s + u * (half_w - r_s)
            a_y = r_s + u * (half_t - r_s)
            tip = b.ring(z_tip + u * tip_len, 1.0 / np.sqrt((c / a_x) ** 2 + (s / a_y) ** 2), STEEL)
    else:
        end_r = 0.0 if tip_kind == "cone" else rng.uniform(0.2, 0.45) * r_s
        for u in np.linspace(0.0, 1.0, 5)[1:]:
            tip = b.ring(z_tip + u * tip_len, r_s + u * (end_r - r_s), STEEL)
    parts.append(("tip", sh1, tip))
    return "none", parts


def make_variant(seed: int, n_points: int = 1000, model_points_seed: int = 0) -> Tool:
    """The tool `variant:SEED` of the family (module docstring), in the object frame, named "variant:SEED".

    Args:
        seed: the variant, an integer in [0, MAX_VARIANT_SEED].
        n_points, model_points_seed: its model points (as the built-ins: 1000, seed 0).
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= seed <= MAX_VARIANT_SEED:
        raise InputError(f"variant seed: must be an integer in [0, {MAX_VARIANT_SEED}], got {seed!r}")
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence((VARIANT_STREAM, int(seed)))))
    handled = rng.uniform() < 0.3
    b = LoftBuilder(120)  # 120 columns: every polygon of POLYGON_SIDES has its corners on vertices
    symmetry, parts = (_handled if handled else _stick)(b, rng)
    for name, first, last in parts:
        b.part(name, first, last)
    return finish_tool(f"{VARIANT_PREFIX}{int(seed)}", b, symmetry, n_points, model_points_seed)

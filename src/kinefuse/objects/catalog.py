"""The built-in tools: pencil, screwdriver, marker. Dimensions in metres; see docs/objects.md.

Each tool is lofted along +z (kinefuse.objects.loft), then translated so that its bounding-box centre is the
origin. Colours are RGBA uint8 per face.
"""

from __future__ import annotations

import numpy as np

from kinefuse.errors import InputError
from kinefuse.objects.loft import LoftBuilder, regular_polygon_radius
from kinefuse.objects.tool import Tool

# colours, RGBA uint8
YELLOW = (240, 190, 20, 255)
BLUE = (30, 80, 210, 255)
RED = (200, 30, 30, 255)
WOOD = (215, 170, 120, 255)
GRAPHITE = (45, 45, 50, 255)
PINK = (235, 130, 150, 255)
SILVER = (175, 175, 180, 255)
STEEL = (150, 155, 165, 255)
BLACK = (25, 25, 25, 255)
WHITE = (235, 235, 230, 255)

# pencil (m)
PENCIL_LENGTH = 0.150
PENCIL_ACROSS_CORNERS = 0.008  # hexagon, centre-to-corner 4 mm; across flats 6.93 mm
PENCIL_ERASER = (0.0, 0.006, 0.0029)  # z from, z to, radius
PENCIL_FERRULE = (0.006, 0.014, 0.0034)  # round metal sleeve, thinner than the hexagon's flats
PENCIL_BAND = (0.014, 0.020)  # red band painted on the hexagonal body
PENCIL_CONE_START = 0.130  # sharpening cone: radius 4 mm here, 0 at the tip
PENCIL_LEAD_RADIUS = 0.001  # graphite shows where the cone is thinner than this

# screwdriver (m)
SCREWDRIVER_HANDLE = (0.0, 0.090, 0.0125)  # z from, z to, radius over the flute ridges
SCREWDRIVER_FLUTE_DEPTH = 0.0009  # 6 shallow flutes
SCREWDRIVER_NOSE_RADIUS = 0.007
SCREWDRIVER_SHAFT = (0.090, 0.170, 0.0025)  # z from, z to, radius
SCREWDRIVER_BLADE = (0.160, 0.0030, 0.0004)  # blade starts at z; tip half-width (x), tip half-thickness (y)

# marker (m)
MARKER_LENGTH = 0.130
MARKER_CAP = (0.0, 0.030, 0.0090)  # posted cap at the back: z from, z to, radius
MARKER_BODY_RADIUS = 0.0086
MARKER_SHOULDER = (0.112, 0.120, 0.0040)  # cone from the body radius to this radius
MARKER_NIB = (0.120, 0.0025)  # felt nib: cone from this radius to the tip

# seed of the model points of the built-in tools
MODEL_POINTS_SEED = 0


def finish_tool(name: str, builder: LoftBuilder, symmetry: str, n_points: int, seed: int) -> Tool:
    """Build the loft, centre its bounding box on the origin and make the Tool (tip on the axis at +z)."""
    mesh, parts = builder.build()
    center = mesh.bounds.mean(axis=0)
    mesh.apply_translation(-center)
    for _, part in parts:
        part.apply_translation(-center)
    # the loft's last ring is an apex or a fan around a centre vertex on the z axis: the tip, on the axis
    tip = np.array([0.0, 0.0, mesh.bounds[1, 2]]) - np.array([center[0], center[1], 0.0])
    return Tool.build(
        name,
        mesh,
        [p for _, p in parts],
        symmetry=symmetry,
        tip_point=tip,
        part_names=tuple(n for n, _ in parts),
        n_points=n_points,
        seed=seed,
    )


def make_pencil(n_points: int = 1000, seed: int = MODEL_POINTS_SEED, m: int = 72) -> Tool:
    """A sharpened hexagonal pencil, 150 mm long, 8 mm across the hexagon's corners (6.93 mm across flats).

    From the back (-z) to the tip (+z): pink eraser, silver ferrule, red band, yellow hexagonal body with the
    flat facing +y painted blue, wood cone sharpened into the hexagon (scalloped edges, as a real pencil), and
    the graphite point. The blue flat breaks the 6-fold symmetry of the hexagon, so the symmetry is "none".
    Hexagon corners lie at angles 0, 60, ... deg about +z (the x extent is 8 mm, the y extent 6.93 mm).

    Args:
        n_points: model points; seed: their sampling seed; m: vertices per ring (a multiple of 6).
    """
    if m % 6:
        raise InputError(f"m: must be a multiple of 6 for the pencil, got {m}")
    b = LoftBuilder(m)
    theta = b.theta
    R = PENCIL_ACROSS_CORNERS / 2.0
    hexagon = regular_polygon_radius(theta, 6, R)
    z0, z1, r_e = PENCIL_ERASER
    b.cap_colors = [np.array(PINK, np.uint8), np.array(GRAPHITE, np.uint8)]
    e0 = b.ring(z0, r_e - 0.0005)
    b.ring(z0 + 0.0006, r_e, PINK)
    e1 = b.ring(z1, r_e, PINK)
    f0 = b.ring(PENCIL_FERRULE[0], PENCIL_FERRULE[2], PINK)  # step out: the back face of the ferrule
    f1 = b.ring(PENCIL_FERRULE[1], PENCIL_FERRULE[2], SILVER)
    h0 = b.ring(PENCIL_BAND[0], hexagon, SILVER)  # step out: the back face of the hexagonal body
    b.ring(PENCIL_BAND[1], hexagon, RED)
    body = np.tile(np.array(YELLOW, np.uint8), (m, 1))
    mid = theta + np.pi / m  # column mid-angles
    body[np.abs(mid - np.pi / 2) < np.pi / 6] = BLUE  # the flat facing +y (between corners at 60 and 120 deg)
    h1 = b.ring(PENCIL_CONE_START, hexagon, body)
    # cone radius falls linearly from R at the cone start to 0 at the tip; the sharpened section is the
    # hexagon intersected with the cone. A ring at every height where the cone meets a column of the
    # hexagon makes each column exactly piecewise linear.
    slope = R / (PENCIL_LENGTH - PENCIL_CONE_START)

    def cone_r(z: float) -> float:
        return (PENCIL_LENGTH - z) * slope

    kinks = sorted({PENCIL_LENGTH - float(h) / slope for h in np.unique(np.round(hexagon, 12))})
    for z in kinks:
        if z > PENCIL_CONE_START + 1e-9:
            s = b.ring(z, np.minimum(hexagon, cone_r(z)), WOOD)
    z_lead = PENCIL_LENGTH - PENCIL_LEAD_RADIUS / slope
    b.ring(z_lead, cone_r(z_lead), WOOD)
    tip = b.ring(PENCIL_LENGTH, 0.0, GRAPHITE)
    b.part("eraser", e0, e1)
    b.part("ferrule", f0, f1)
    b.part("body", h0, h1)
    b.part("shoulder", h1, s)
    b.part("cone", s, tip)
    return finish_tool("pencil", b, "none", n_points, seed)


def make_screwdriver(n_points: int = 1000, seed: int = MODEL_POINTS_SEED, m: int = 72) -> Tool:
    """A flat-blade screwdriver, 170 mm long: a fluted 25 mm handle (90 mm) and a 5 mm steel shaft (80 mm).

    The red handle has 6 shallow flutes (25 mm over the ridges, 23.2 mm in the grooves) and a yellow stripe
    on the ridge facing +x; the blade flattens over the last 10 mm to 6 mm wide (along x) and 0.8 mm thick
    (along y), ending in a flat tip face whose centre is the tip point. The blade alone has a 2-fold symmetry
    about the axis; the stripe breaks it, so the symmetry is "none".

    Args:
        n_points: model points; seed: their sampling seed; m: vertices per ring (a multiple of 12).
    """
    if m % 12:
        raise InputError(f"m: must be a multiple of 12 for the screwdriver, got {m}")
    b = LoftBuilder(m)
    theta = b.theta
    hz0, hz1, r_h = SCREWDRIVER_HANDLE
    fluted = r_h - SCREWDRIVER_FLUTE_DEPTH * 0.5 * (1.0 - np.cos(6.0 * theta))
    handle = np.tile(np.array(RED, np.uint8), (m, 1))
    mid = theta + np.pi / m
    handle[np.abs(np.angle(np.exp(1j * mid))) < np.pi / 12] = YELLOW  # stripe on the +x ridge
    b.cap_colors = [np.array(BLACK, np.uint8), np.array(STEEL, np.uint8)]
    d0 = b.ring(hz0, 0.6 * fluted)
    for dz, s in ((0.0015, 0.82), (0.0035, 0.93), (0.0065, 0.985), (0.010, 1.0)):
        d1 = b.ring(hz0 + dz, s * fluted, BLACK if dz <= 0.0015 else handle)
    t0 = b.ring(0.075, fluted, handle)
    for zz, w in ((0.080, 0.45), (0.085, 0.8)):
        b.ring(zz, (1 - w) * fluted + w * SCREWDRIVER_NOSE_RADIUS, RED)
    t1 = b.ring(hz1, SCREWDRIVER_NOSE_RADIUS, BLACK)
    sz0, sz1, r_s = SCREWDRIVER_SHAFT
    s0 = b.ring(sz0, r_s, BLACK)  # step in: the front face of the handle
    bz, half_w, half_t = SCREWDRIVER_BLADE
    s1 = b.ring(bz, r_s, STEEL)
    c, s = np.cos(theta), np.sin(theta)
    for u in (0.3, 0.6, 0.85, 1.0):
        a_x = r_s + u * (half_w - r_s)
        a_y = r_s + u * (half_t - r_s)
        rho = 1.0 / np.sqrt((c / a_x) ** 2 + (s / a_y) ** 2)  # ellipse with semi-axes a_x, a_y
        tip = b.ring(bz + u * (sz1 - bz), rho, STEEL)
    b.part("handle_back", d0, d1)
    b.part("handle", d1, t0)
    b.part("handle_nose", t0, t1)
    b.part("shaft", s0, s1)
    b.part("blade", s1, tip)
    return finish_tool("screwdriver", b, "none", n_points, seed)


def make_marker(n_points: int = 1000, seed: int = MODEL_POINTS_SEED, m: int = 48) -> Tool:
    """A felt-tip marker, 130 mm long, 18 mm across the blue cap posted on its back end.

    From the back: blue cap (18 mm, 30 mm long, chamfered end), white body (17.2 mm), white shoulder cone,
    blue conical felt nib ending in a point (the tip). Round everywhere, so the symmetry is "axis" (the mesh
    is a 48-gon; the deviation from a circle is under 0.02 mm).

    Args:
        n_points: model points; seed: their sampling seed; m: vertices per ring.
    """
    b = LoftBuilder(m)
    cz0, cz1, r_c = MARKER_CAP
    b.cap_colors = [np.array(BLUE, np.uint8), np.array(BLUE, np.uint8)]
    c0 = b.ring(cz0, r_c - 0.0012)
    b.ring(cz0 + 0.0012, r_c, BLUE)
    c1 = b.ring(cz1, r_c, BLUE)
    b0 = b.ring(cz1, MARKER_BODY_RADIUS, BLUE)  # step in: the front edge of the cap
    sz0, sz1, r_sh = MARKER_SHOULDER
    b1 = b.ring(sz0, MARKER_BODY_RADIUS, WHITE)
    n0 = b.ring(sz1, r_sh, WHITE)
    nz, r_n = MARKER_NIB
    n1 = b.ring(nz, r_n, WHITE)  # step in: the nib leaves the shoulder
    tip = b.ring(MARKER_LENGTH, 0.0, BLUE)
    b.part("cap", c0, c1)
    b.part("body", b0, b1)
    b.part("shoulder", b1, n0)
    b.part("nib", n1, tip)
    return finish_tool("marker", b, "axis", n_points, seed)


BUILDERS = {"pencil": make_pencil, "screwdriver": make_screwdriver, "marker": make_marker}

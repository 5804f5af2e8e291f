"""Procedural laptops: base with keyboard (real key caps) and touchpad, hinge, open lid with
a screen and bezel, optional logo on the back.

Canonical frame (see :mod:`cass.categories`): hinge along x, the base lying in the x-z
plane at the bottom with its front edge towards +z, the lid rising from the hinge at the
back (-z) and leaning back by its opening angle (70-150 degrees between base and lid).
Width (x) 0.28-0.40 m.
"""

from __future__ import annotations

import numpy as np

from cass.shapes import materials as mat
from cass.shapes.builder import MeshBuilder
from cass.shapes.primitives import plain_box, rounded_box
from cass.shapes.profiles import Profile, revolve
from cass.shapes.solids import box_sdf, revolved_sdf

__all__ = ["generate", "WIDTH", "OPEN_ANGLE_DEG"]

WIDTH = (0.28, 0.40)  # metres
OPEN_ANGLE_DEG = (70.0, 150.0)

# key widths (in key pitches) of the rows, back to front; the first is the function row
_ROWS = (
    [1.0] * 15,
    [1.0] * 13 + [2.0],
    [1.5] + [1.0] * 12 + [1.5],
    [1.75] + [1.0] * 11 + [2.25],
    [2.25] + [1.0] * 10 + [2.75],
    [1.0, 1.0, 1.0, 1.25, 5.5, 1.25, 1.0, 1.0, 1.0, 1.0],
)


def _rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _keys(pitch: float, x0: float, z0: float, y: float, height: float, gap: float):
    """All key caps as boxes: ``vertices (V, 3)``, ``faces (F, 3)`` and the keyboard's far edge."""
    centres, halves = [], []
    z = z0
    for r, row in enumerate(_ROWS):
        depth = pitch * (0.62 if r == 0 else 1.0)
        x = x0
        for w in row:
            halves.append([(w * pitch - gap) / 2, height / 2, (depth - gap) / 2])
            centres.append([x + w * pitch / 2, y + height / 2, z + depth / 2])
            x += w * pitch
        z += depth
    unit_v, unit_f = plain_box([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])
    centres, halves = np.asarray(centres), np.asarray(halves)
    verts = (unit_v[None] * halves[:, None] + centres[:, None]).reshape(-1, 3)
    faces = (unit_f[None] + 8 * np.arange(len(centres))[:, None, None]).reshape(-1, 3)
    return verts, faces, z


def generate(rng: np.random.Generator) -> tuple[MeshBuilder, dict]:
    """Draw one laptop.

    Args:
        rng: the instance's random generator.

    Returns:
        The filled :class:`MeshBuilder` and the generator parameters (``meta``), including
        ``open_angle_deg``.
    """
    u = rng.uniform
    width = u(WIDTH[0] + 0.003, WIDTH[1] - 0.003)
    depth = width * u(0.63, 0.73)
    t_base = u(0.011, 0.021)
    t_lid = u(0.0045, 0.009)
    lid_len = depth * u(0.94, 0.99)
    angle = np.radians(u(OPEN_ANGLE_DEG[0] + 2, OPEN_ANGLE_DEG[1] - 2))
    corner = u(0.002, min(0.007, t_base * 0.45))

    body = mat.pick(rng, "laptop")
    metal = bool(body.mean() > 0.5 or rng.random() < 0.5)
    spec_body = 0.6 if metal else 0.3
    keys_dark = body.mean() > 0.45 and rng.random() < 0.7
    key_c = mat.jitter(rng, (0.06, 0.06, 0.07), 0.02) if keys_dark else mat.shade(body, 0.85)
    well_c = mat.shade(body, 0.8) if keys_dark else mat.shade(body, 0.92)
    pad_c = mat.shade(body, 0.93) if rng.random() < 0.7 else mat.jitter(rng, (0.1, 0.1, 0.11), 0.02)

    # -- layout of the deck ----------------------------------------------------------------
    pitch = min(0.019, width * u(0.82, 0.88) / 15)
    kb_w = 15 * pitch
    kb_d = pitch * (5 + 0.62)
    margin_back = u(0.012, 0.022)
    kz0 = -depth / 2 + margin_back + 0.004
    kz1 = kz0 + kb_d
    pad_z0 = kz1 + u(0.008, 0.014)
    pad_z1 = depth / 2 - u(0.01, 0.016)
    pad_w = min(u(0.09, 0.15), width * 0.45)
    well = 0.003  # keyboard well margin around the keys
    b_half = np.array([width / 2, t_base / 2, depth / 2])
    bv, bf, bflat = rounded_box(
        b_half,
        corner,
        band=2,
        divisions=(6, 1, 6),
        breaks=(
            (-kb_w / 2 - well, kb_w / 2 + well, -pad_w / 2, pad_w / 2),
            (),
            (kz0 - well, kz1 + well, pad_z0, pad_z1),
        ),
    )
    top = bflat[:, 1] >= b_half[1] - 1e-9
    bx, bz = bflat[:, 0], bflat[:, 2]
    cols = np.broadcast_to(body, (len(bv), 3)).copy()
    spec = np.full(len(bv), spec_body)
    in_well = top & (np.abs(bx) <= kb_w / 2 + well) & (bz >= kz0 - well) & (bz <= kz1 + well)
    cols[in_well] = well_c
    in_pad = top & (np.abs(bx) <= pad_w / 2) & (bz >= pad_z0) & (bz <= pad_z1)
    cols[in_pad] = pad_c
    spec[in_pad] = 0.5
    bv[:, 1] += t_base / 2
    b = MeshBuilder()
    b.add("base", bv, bf, cols, spec, solid=box_sdf((0.0, t_base / 2, 0.0), b_half, corner))

    key_h = u(0.0007, 0.0014)
    kv, kf, _ = _keys(pitch, -kb_w / 2, kz0, t_base - 0.0004, key_h + 0.0004, pitch * u(0.13, 0.22))
    b.add("keys", kv, kf, key_c, 0.25)

    # -- hinge -----------------------------------------------------------------------------
    pivot = np.array([0.0, t_base, -depth / 2 + u(0.004, 0.009)])
    r_h = u(0.0035, min(0.007, t_base * 0.45))
    h_len = width * u(0.45, 0.85)
    hp = (
        Profile(0.0, -h_len / 2)
        .line_to(r_h * 0.85, -h_len / 2)
        .quad_to((r_h, -h_len / 2), (r_h, -h_len / 2 + r_h * 0.3), 2)
        .line_to(r_h, h_len / 2 - r_h * 0.3, 1)
        .quad_to((r_h, h_len / 2), (r_h * 0.85, h_len / 2), 2)
    )
    hp.line_to(0.0, h_len / 2)
    hinge = revolve(hp, 20)
    y_to_x = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    h_at = pivot + np.array([0.0, -r_h * 0.35, 0.0])
    hv = hinge.vertices @ y_to_x.T + h_at
    b.add(
        "hinge",
        hv,
        hinge.faces,
        mat.shade(body, 0.7),
        spec_body,
        solid=revolved_sdf(hp.points(), h_at, y_to_x),
    )

    # -- lid -------------------------------------------------------------------------------
    lid_w = width * u(0.985, 1.0)
    bez_side, bez_top, bez_bot = u(0.005, 0.012), u(0.006, 0.014), u(0.012, 0.024)
    sx0, sx1 = -lid_w / 2 + bez_side, lid_w / 2 - bez_side
    sz0, sz1 = bez_bot, lid_len - bez_top  # along the lid, from the hinge
    screen_on = rng.random() < 0.55
    windows = []
    if screen_on:
        for _ in range(int(rng.integers(0, 3))):
            wx0 = u(sx0, sx0 + (sx1 - sx0) * 0.5)
            wz0 = u(sz0, sz0 + (sz1 - sz0) * 0.4)
            windows.append(
                (wx0, wx0 + (sx1 - sx0) * u(0.25, 0.45), wz0, wz0 + (sz1 - sz0) * u(0.3, 0.5))
            )
    l_half = np.array([lid_w / 2, t_lid / 2, lid_len / 2])
    xb = [sx0, sx1] + [c for w in windows for c in w[:2]]
    zb = [c - lid_len / 2 for c in [sz0, sz1] + [c for w in windows for c in w[2:]]]
    lv, lf, lflat = rounded_box(
        l_half, min(corner, t_lid * 0.45), band=2, divisions=(8, 1, 6), breaks=(xb, (), zb)
    )
    inner = lflat[:, 1] <= -l_half[1] + 1e-9  # faces the keyboard when closed
    lx, lz = lflat[:, 0], lflat[:, 2] + lid_len / 2
    lcols = np.broadcast_to(body, (len(lv), 3)).copy()
    lspec = np.full(len(lv), spec_body)
    bezel_c = mat.jitter(rng, (0.05, 0.05, 0.06), 0.02) if rng.random() < 0.75 else body
    lcols[inner] = bezel_c
    lspec[inner] = 0.4
    scr = inner & (lx >= sx0) & (lx <= sx1) & (lz >= sz0) & (lz <= sz1)
    if screen_on:
        c0, c1 = mat.vivid(rng), mat.vivid(rng) * 0.5
        gz = np.clip((lz[scr] - sz0) / (sz1 - sz0), 0, 1)
        g = 0.5 * gz + 0.5 * np.clip((lx[scr] - sx0) / (sx1 - sx0), 0, 1)
        lcols[scr] = c1 + (c0 - c1) * g[:, None]
        for wx0, wx1, wz0, wz1 in windows:
            win = scr & (lx >= wx0) & (lx <= wx1) & (lz >= wz0) & (lz <= wz1)
            lcols[win] = mat.jitter(rng, (0.92, 0.92, 0.94), 0.03)
    else:
        lcols[scr] = mat.jitter(rng, (0.03, 0.035, 0.05), 0.01)
    lspec[scr] = mat.SPECULAR["screen"]
    # closed pose: lying on the base, screen side down, starting at the hinge line
    lid_r = min(corner, t_lid * 0.45)
    offset = np.array([0.0, t_lid / 2, lid_len / 2])
    rot = _rot_x(-angle)
    lv = (lv + offset) @ rot.T + pivot
    b.add("lid", lv, lf, lcols, lspec, solid=box_sdf(rot @ offset + pivot, l_half, lid_r, rot))

    if rng.random() < 0.6:
        # logo on the back of the lid: a thin disc
        r_logo = u(0.008, 0.018)
        dp = Profile(0.0, 0.0).line_to(r_logo, 0.0).line_to(r_logo, 0.0005).line_to(0.0, 0.0005)
        disc = revolve(dp, 24)
        dv = disc.vertices + np.array([0.0, t_lid - 0.0002, lid_len * 0.55])
        dv = dv @ rot.T + pivot
        logo_c = mat.shade(body, 1.35) if body.mean() < 0.5 else mat.shade(body, 0.75)
        b.add("logo", dv, disc.faces, logo_c, 0.8)
    meta = {
        "open_angle_deg": float(np.degrees(angle)),
        "width": width,
        "depth": depth,
        "base_thickness": t_base,
        "lid_thickness": t_lid,
        "lid_length": lid_len,
        "screen": "on" if screen_on else "off",
        "keys": int(sum(len(r) for r in _ROWS)),
    }
    return b, meta

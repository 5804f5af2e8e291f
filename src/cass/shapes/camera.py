"""Procedural cameras: DSLR, mirrorless, compact and retro rangefinder styles.

Pieces: a body box with rounded edges; a lens barrel along +z (mount, rubber focus/zoom
rings with knurling, accent ring, recessed front glass; telescoping stages on compacts);
a hand grip on the -x side (the right hand of a photographer behind the camera); a
pentaprism hump or electronic viewfinder; dials, shutter button, hot shoe, a flash
window and a rear screen. Canonical frame: bottom on -y, lens along +z. Width 0.09-0.16 m.
"""

from __future__ import annotations

import numpy as np

from cass.shapes import materials as mat
from cass.shapes.builder import MeshBuilder
from cass.shapes.primitives import plain_box, rounded_box, taper
from cass.shapes.profiles import Profile, revolve
from cass.shapes.solids import box_sdf, revolved_sdf

__all__ = ["generate", "WIDTH"]

WIDTH = (0.09, 0.16)  # metres, x extent
_KINDS = ("dslr", "mirrorless", "compact", "retro")
_BLACK, _RUBBER, _METAL, _GLASS, _ACCENT, _PRINT = 0, 1, 2, 3, 4, 5

_Y_TO_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # maps +y to +z


def _params(rng: np.random.Generator, kind: str) -> dict:
    u = rng.uniform
    if kind == "dslr":
        return dict(
            w=u(0.125, 0.152),
            h=u(0.08, 0.095),
            d=u(0.05, 0.065),
            r=u(0.008, 0.013),
            lens_r=u(0.031, 0.039),
            lens_len=u(0.045, 0.1),
            grip=u(0.018, 0.026),
        )
    if kind == "mirrorless":
        return dict(
            w=u(0.112, 0.135),
            h=u(0.064, 0.078),
            d=u(0.033, 0.045),
            r=u(0.005, 0.009),
            lens_r=u(0.026, 0.034),
            lens_len=u(0.028, 0.07),
            grip=u(0.01, 0.02),
        )
    if kind == "compact":
        return dict(
            w=u(0.094, 0.112),
            h=u(0.055, 0.066),
            d=u(0.022, 0.032),
            r=u(0.004, 0.009),
            lens_r=u(0.014, 0.021),
            lens_len=u(0.008, 0.032),
            grip=u(0.0, 0.006),
        )
    return dict(
        w=u(0.118, 0.14),
        h=u(0.066, 0.078),
        d=u(0.03, 0.04),
        r=u(0.003, 0.006),
        lens_r=u(0.022, 0.029),
        lens_len=u(0.014, 0.035),
        grip=u(0.0, 0.006),
    )


def _lens_profile(rng: np.random.Generator, kind: str, r: float, length: float, inset: float):
    """Profile ``(r, s)`` of the lens (s along the optical axis from the body's front face)."""
    u = rng.uniform
    prof = Profile(0.0, -inset, _BLACK)
    prof.line_to(r * 1.02, -inset, 2)
    prof.line_to(r * 1.02, -0.0015, 1)  # the part sunk in the body ends on its own ring
    if kind == "compact":
        # telescoping stages, each a little narrower
        prof.set_material(_METAL if rng.random() < 0.5 else _BLACK)
        stages = int(rng.integers(1, 4))
        s = 0.0
        rr = r * 1.12
        prof.line_to(rr, 0.0, 1)
        step = length / stages
        for _ in range(stages):
            prof.line_to(rr, s + step * 0.85, 1)
            rr_next = rr * u(0.84, 0.92)
            prof.line_to(rr_next, s + step * 0.9, 1)
            rr = rr_next
            s += step
        prof.line_to(rr, length, 1)
        front_r = rr
    else:
        mount = u(0.003, 0.006)
        prof.set_material(_METAL if rng.random() < 0.6 else _BLACK)
        prof.line_to(r * 1.02, mount, 1)
        prof.set_material(_BLACK)
        prof.line_to(r, mount + 0.0008, 1)
        # rubber rings between barrel sections
        n_rings = 1 if length < 0.04 else int(rng.integers(1, 3))
        s = mount + 0.0008
        free = length - s - 0.008
        for _ in range(n_rings):
            gap = free * u(0.05, 0.15)
            ring = free * u(0.25, 0.4) / n_rings * 1.5
            prof.line_to(r, s + gap, 1)
            prof.set_material(_RUBBER)
            rr = r * u(1.02, 1.06)
            prof.line_to(rr, s + gap + 0.0008, 1)
            prof.line_to(rr, s + gap + ring - 0.0008, 2)
            prof.set_material(_BLACK)
            prof.line_to(r, s + gap + ring, 1)
            s += gap + ring
        front_r = r * u(1.0, 1.1) if rng.random() < 0.5 else r
        prof.line_to(front_r, length - 0.006, 2)
        if rng.random() < 0.45:
            prof.set_material(_ACCENT)
            prof.line_to(front_r, length - 0.0045, 1)
            prof.set_material(_BLACK)
        prof.line_to(front_r, length, 1)
    # front lip, recessed front element
    lip = min(front_r * u(0.08, 0.16), 0.005)
    glass_r = front_r - lip
    prof.line_to(glass_r + 0.0006, length, 1)
    prof.set_material(_PRINT)
    prof.line_to(glass_r, length - 0.0015, 1)
    prof.set_material(_GLASS)
    recess = u(0.002, 0.006)
    prof.line_to(glass_r * 0.97, length - recess, 1)
    dome = u(0.0, 0.35) * glass_r * 0.3
    prof.quad_to((glass_r * 0.6, length - recess + dome), (0.0, length - recess + dome), 4)
    return prof


def _cylinder(radius: float, height: float, segments: int = 24, bevel: float = 0.0005):
    """A closed bevelled cylinder standing on y = 0: ``Revolved``."""
    bevel = min(bevel, radius * 0.3, height * 0.3)
    p = Profile(0.0, 0.0).line_to(radius - bevel, 0.0).line_to(radius, bevel)
    p.line_to(radius, height - bevel).line_to(radius - bevel, height).line_to(0.0, height)
    return revolve(p, segments)


def generate(rng: np.random.Generator) -> tuple[MeshBuilder, dict]:
    """Draw one camera.

    Args:
        rng: the instance's random generator.

    Returns:
        The filled :class:`MeshBuilder` and the generator parameters (``meta``).
    """
    u = rng.uniform
    kind = str(rng.choice(_KINDS, p=(0.32, 0.3, 0.23, 0.15)))
    p = _params(rng, kind)
    w, h, d = p["w"], p["h"], p["d"]

    body_c = mat.pick(rng, "camera")
    if kind == "compact" and rng.random() < 0.6:
        body_c = mat.pick(rng, "metal") if rng.random() < 0.5 else mat.shade(mat.vivid(rng), 0.8)
    two_tone = kind == "retro" or (kind == "mirrorless" and rng.random() < 0.25)
    top_c = mat.pick(rng, "metal") if two_tone else body_c
    rubber_c = mat.jitter(rng, (0.06, 0.06, 0.06), 0.01)
    metal_c = mat.pick(rng, "metal")
    accent_c = mat.pick(rng, "camera_accent")
    glass_c = mat.jitter(rng, (0.05, 0.06, 0.1), 0.02)
    spec_body = 0.35 if kind != "compact" else 0.6

    # -- lens and grip dimensions (the body's grid follows their footprints) --------------
    lens_r = min(p["lens_r"], (h / 2 - 0.0015) / 1.14)  # rings stay above the body's bottom
    lens_y = h * (u(0.42, 0.48) if kind == "dslr" else u(0.45, 0.52))
    lens_x = u(0.0, 0.012) if kind in ("dslr", "mirrorless") else u(0.005, w / 2 - lens_r - 0.012)
    if kind == "retro":
        lens_x = u(-0.01, 0.01)
    prof = _lens_profile(rng, kind, lens_r, p["lens_len"], inset=0.004)
    r_out = float(prof.points()[:, 0].max())
    lens_y = min(max(lens_y, r_out + 0.001), h - r_out - 0.001)
    has_grip = p["grip"] > 0.003
    if has_grip:
        gw = u(0.026, 0.036) if kind != "compact" else u(0.012, 0.018)
        gh = h * u(0.82, 0.95)
        gd = p["grip"] + min(p["r"] + 0.004, d * 0.6)  # sunk past the body's rounded edge
        g_half, g_r = np.array([gw / 2, gh / 2, gd / 2]), min(gw, gd) * 0.42
        g_at = np.array(
            [-w / 2 + gw / 2 + 0.0008, gh / 2 + (h - gh) * 0.35, d / 2 + p["grip"] - gd / 2]
        )

    b = MeshBuilder()
    # -- body ------------------------------------------------------------------------------
    split_y = h * u(0.62, 0.72)
    half = np.array([w / 2, h / 2, d / 2])
    ring = np.array([-1.0, -0.72, -0.38, 0.0, 0.38, 0.72, 1.0]) * r_out
    x_lines = list(lens_x + ring)
    y_lines = list(lens_y - h / 2 + ring)
    if has_grip:
        x_lines += list(g_at[0] + g_half[0] * np.array([-0.6, 0.0, 0.6]))
        y_lines += list(g_at[1] - h / 2 + g_half[1] * np.array([-0.8, 0.8]))
    bv, bf, bflat = rounded_box(
        half,
        p["r"],
        band=3,
        divisions=(2, 2, 2),
        breaks=((), (split_y - h / 2,), ()),
        lines=(x_lines, y_lines, ()),
    )
    bv[:, 1] += h / 2
    top = bflat[:, 1] + h / 2 >= split_y
    cols = np.where(top[:, None], top_c, body_c)
    if not two_tone:
        cols = cols * mat.speckle(rng, len(bv), 0.04)[:, None]
    b.add(
        "body",
        bv,
        bf,
        cols,
        np.where(top, 0.7 if two_tone else spec_body, spec_body),
        solid=box_sdf((0.0, h / 2, 0.0), half, p["r"]),
    )

    # -- lens ------------------------------------------------------------------------------
    lens = revolve(prof, 40)
    m = prof.materials()[lens.point]
    lc = np.empty((len(m), 3))
    ls = np.full(len(m), 0.35)
    lc[m == _BLACK] = mat.shade(body_c, 0.8) if kind != "compact" else body_c
    lc[m == _METAL] = metal_c
    ls[m == _METAL] = mat.SPECULAR["metal"]
    rub = m == _RUBBER
    knurl = np.cos(lens.theta[rub] * 20) > 0
    lc[rub] = np.where(knurl[:, None], rubber_c, rubber_c * 1.8)
    ls[rub] = mat.SPECULAR["rubber"]
    lc[m == _ACCENT] = accent_c
    lc[m == _PRINT] = (0.6, 0.6, 0.6)
    lc[m == _GLASS] = glass_c
    ls[m == _GLASS] = 1.0
    lens_at = np.array([lens_x, lens_y, d / 2])
    lv = lens.vertices @ _Y_TO_Z.T + lens_at
    b.add("lens", lv, lens.faces, lc, ls, solid=revolved_sdf(prof.points(), lens_at, _Y_TO_Z))

    # -- grip ------------------------------------------------------------------------------
    if has_grip:
        gv, gf, _ = rounded_box(g_half, g_r, band=3, divisions=(1, 2, 1))
        gv += g_at
        grip_c = rubber_c * mat.speckle(rng, len(gv), 0.15)[:, None]
        b.add("grip", gv, gf, grip_c, mat.SPECULAR["rubber"], solid=box_sdf(g_at, g_half, g_r))

    # -- top: prism / viewfinder, dials, shutter ------------------------------------------
    top_y = h
    if kind == "dslr" or (kind == "mirrorless" and rng.random() < 0.7):
        pw = lens_r * u(1.5, 1.9) if kind == "dslr" else u(0.032, 0.045)
        ph = u(0.018, 0.026) if kind == "dslr" else u(0.011, 0.017)
        pd = d * u(0.7, 0.9)
        p_half = np.array([pw / 2, ph / 2 + 0.003, pd / 2])
        pv, pf, _ = rounded_box(p_half, 0.004, band=2, divisions=(2, 1, 2))
        pv[:, 1] += p_half[1]
        sx, sz = u(0.55, 0.75), u(0.7, 0.85)
        pv = taper(pv, 0.0, ph + 0.006, sx, sz)
        p_at = np.array([lens_x, h - 0.006, -d * 0.05])
        pv += p_at

        def untaper(q, sx=sx, sz=sz, hh=ph + 0.006, dy=p_half[1]):
            t = np.clip(q[:, 1] / hh, 0.0, 1.0)
            return np.stack(
                [q[:, 0] / (1 + t * (sx - 1)), q[:, 1] - dy, q[:, 2] / (1 + t * (sz - 1))], 1
            )

        b.add(
            "viewfinder", pv, pf, top_c, spec_body, solid=box_sdf(p_at, p_half, 0.004, warp=untaper)
        )
        top_y = h + ph
        # hot shoe
        sv, sf = plain_box([lens_x, top_y + 0.0012, -d * 0.05], [0.009, 0.0012, 0.009])
        b.add("hot_shoe", sv, sf, metal_c, mat.SPECULAR["metal"])
        # eyepiece at the back
        ev, ef, _ = rounded_box([0.012, 0.009, 0.004], 0.003, band=2)
        ev += np.array([lens_x, h - 0.004, -d / 2 - 0.002])
        b.add("eyepiece", ev, ef, rubber_c, mat.SPECULAR["rubber"])
    # mode dial on the +x shoulder, shutter button over the grip
    dial_r = u(0.009, 0.014) if kind != "compact" else u(0.005, 0.008)
    dial = _cylinder(dial_r, u(0.004, 0.008), 28)
    dv = dial.vertices + np.array([w / 2 - dial_r - 0.01, h - 0.0005, -d * 0.1])
    knurl = np.cos(dial.theta * 14) > 0
    dcol = np.where(knurl[:, None], mat.shade(top_c, 0.7), top_c)
    b.add("dial", dv, dial.faces, dcol, 0.5)
    btn = _cylinder(u(0.004, 0.006), u(0.002, 0.004), 20)
    bx = -w / 2 + 0.015 if has_grip else -w / 2 + u(0.012, 0.025)
    btv = btn.vertices + np.array([bx, h - 0.0005, d * 0.15 + p["grip"] * 0.5])
    b.add("shutter", btv, btn.faces, metal_c if rng.random() < 0.5 else mat.shade(body_c, 1.2), 0.7)

    # -- flash window, viewfinder window, rear screen --------------------------------------
    if kind in ("compact", "retro") or rng.random() < 0.3:
        fw, fh, fy = u(0.007, 0.012), 0.004, h * u(0.78, 0.86)
        left = -w / 2 + (gw + 0.0008 if has_grip else p["r"]) + fw + u(0.003, 0.01)
        fx = left if kind != "retro" else w / 2 - p["r"] - fw - u(0.003, 0.012)
        clear_of_lens = (
            abs(fx - lens_x) > r_out + fw + 0.002 or abs(fy - lens_y) > r_out + fh + 0.002
        )
        if clear_of_lens and fy + fh < h - p["r"] * 0.5:
            fv, ff = plain_box([fx, fy, d / 2 + 0.0005], [fw, fh, 0.0008])
            b.add("flash", fv, ff, mat.jitter(rng, (0.9, 0.9, 0.88), 0.03), 0.8)
    if kind == "retro":
        wx = -w / 2 + (gw + 0.0008 if has_grip else p["r"]) + 0.011
        wv, wf = plain_box([wx, h * 0.82, d / 2 + 0.0005], [0.008, 0.005, 0.0008])
        b.add("finder_window", wv, wf, glass_c, 1.0)
    sw, sh = w * u(0.5, 0.65), h * u(0.5, 0.7)
    sv, sf = plain_box([w * 0.08, h * 0.45, -d / 2 - 0.0004], [sw / 2, sh / 2, 0.0008])
    b.add("screen", sv, sf, mat.jitter(rng, (0.03, 0.035, 0.045), 0.01), mat.SPECULAR["screen"])
    meta = {
        "kind": kind,
        "width": w,
        "body_height": h,
        "body_depth": d,
        "lens_radius": lens_r,
        "lens_length": p["lens_len"],
        "grip": p["grip"],
    }
    return b, meta

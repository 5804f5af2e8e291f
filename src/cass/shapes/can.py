"""Procedural cans: drink cans (domed base, tapered neck, recessed lid, pull tab), slim
energy-drink cans, food cans (beaded wall, seamed rims, paper label) and squat tuna-style
cans. The printed wrap is baked into vertex colours. Height 0.06-0.17 m.
"""

from __future__ import annotations

import numpy as np

from cass.shapes import materials as mat
from cass.shapes.builder import MeshBuilder
from cass.shapes.primitives import rounded_box
from cass.shapes.profiles import Profile, revolve
from cass.shapes.solids import revolved_sdf

__all__ = ["generate", "HEIGHT"]

HEIGHT = (0.06, 0.17)  # metres
_KINDS = ("drink", "slim", "food", "tuna")
_METAL, _PRINT = 0, 1


def _drink_profile(rng: np.random.Generator, h: float, r: float, breaks) -> tuple[Profile, dict]:
    dome = rng.uniform(0.006, 0.011)
    ring_r = r * rng.uniform(0.7, 0.8)
    neck_h = rng.uniform(0.008, 0.014)
    lid_r = r * rng.uniform(0.8, 0.88)
    rim_h = 0.0007
    recess = rng.uniform(0.003, 0.0045)
    prof = Profile(0.0, dome, _METAL)
    prof.quad_to((ring_r * 0.6, dome), (ring_r - 0.002, 0.0015), 4)
    prof.quad_to((ring_r, 0.0), (ring_r + 0.002, 0.0005), 2)
    prof.quad_to((r * 0.98, 0.002), (r, 0.01), 3)
    prof.set_material(_PRINT)
    y_top = h - rim_h - neck_h
    prof.line_to(r, y_top, 6, breaks=breaks)
    prof.set_material(_METAL)
    prof.curve_to(
        (r, y_top + neck_h * 0.5),
        (lid_r + 0.0012, h - rim_h - neck_h * 0.3),
        (lid_r + 0.0012, h - rim_h),
        4,
    )
    prof.arc((lid_r + 0.0005, h - rim_h), 0.0007, 0.0, np.pi, 4)
    # the arc ends just inside the rim; go down into the recessed lid
    prof.line_to(lid_r - 0.0002, h - recess, 2)
    prof.line_to(lid_r - 0.002, h - recess - 0.0006, 1)
    prof.line_to(0.0, h - recess - 0.0006, 4)
    return prof, {"print_y": (0.01, y_top), "lid_radius": lid_r, "lid_y": h - recess - 0.0006}


def _food_profile(
    rng: np.random.Generator, h: float, r: float, beads: int, breaks
) -> tuple[Profile, dict]:
    lip = rng.uniform(0.0012, 0.002)
    seam_h = rng.uniform(0.003, 0.0045)
    recess = rng.uniform(0.002, 0.004)
    inner = r - rng.uniform(0.002, 0.0035)
    prof = Profile(0.0, recess, _METAL)
    prof.line_to(inner - 0.002, recess, 4)
    prof.quad_to((inner, recess), (inner, 0.0015), 2)
    prof.quad_to((inner, 0.0), (inner + 0.0015, 0.0), 1)
    prof.line_to(r + lip - 0.0006, 0.0, 1)
    prof.quad_to((r + lip, 0.0), (r + lip, 0.0008), 1)
    prof.line_to(r + lip, seam_h, 1)
    prof.line_to(r, seam_h + 0.0012, 1)
    prof.set_material(_PRINT)
    y0, y1 = seam_h + 0.002, h - seam_h - 0.002
    ys = [y0]
    if beads:
        pitch = (y1 - y0) / (beads + 1)
        for i in range(1, beads + 1):
            yc = y0 + i * pitch
            ys += [yc - 0.0025, yc - 0.0008, yc + 0.0008, yc + 0.0025]
    ys.append(y1)
    rs = np.full(len(ys), r)
    if beads:
        rs[2::4] = r - 0.0012
        rs[3::4] = r - 0.0012
    prof.line_to(r, y0, 1)
    for y, rr in zip(ys[1:], rs[1:], strict=True):
        prof.line_to(rr, y, 1, breaks=breaks)
    prof.set_material(_METAL)
    prof.line_to(r, h - seam_h - 0.0012, 1)
    prof.line_to(r + lip, h - seam_h, 1)
    prof.line_to(r + lip, h - 0.0008, 1)
    prof.quad_to((r + lip, h), (r + lip - 0.0006, h), 1)
    prof.line_to(inner + 0.0015, h, 1)
    prof.quad_to((inner, h), (inner, h - 0.0015), 1)
    prof.quad_to((inner, h - recess), (inner - 0.002, h - recess), 2)
    rings = rng.integers(0, 3)
    for i in range(int(rings)):
        rc = inner * (0.75 - 0.22 * i)
        prof.line_to(rc + 0.001, h - recess, 2)
        prof.line_to(rc, h - recess - 0.0008, 1)
        prof.line_to(rc - 0.001, h - recess, 1)
    prof.line_to(0.0, h - recess, 3)
    return prof, {"print_y": (seam_h, h - seam_h), "lid_radius": inner, "lid_y": h - recess}


def generate(rng: np.random.Generator) -> tuple[MeshBuilder, dict]:
    """Draw one can.

    Args:
        rng: the instance's random generator.

    Returns:
        The filled :class:`MeshBuilder` and the generator parameters (``meta``).
    """
    kind = str(rng.choice(_KINDS, p=(0.4, 0.15, 0.3, 0.15)))
    u = rng.uniform
    if kind == "drink":
        h, r = u(0.11, 0.135), u(0.031, 0.0335)
    elif kind == "slim":
        h, r = u(0.13, 0.168), u(0.026, 0.029)
    elif kind == "food":
        h, r = u(0.08, 0.125), u(0.033, 0.05)
    else:
        h, r = u(0.061, 0.075), u(0.04, 0.05)
    metal = mat.pick(rng, "metal") if rng.random() < 0.8 else mat.pick(rng, "gold")
    print_y = (0.0, h)
    wrap = mat.random_label(rng, aspect=2 * np.pi * r / (h * 0.8), wrap=True)
    if kind in ("food", "tuna") and rng.random() < 0.25:
        wrap = mat.LabelDesign(background=metal)  # unlabelled tin
    # label heights are known relative to the printable band; use nominal bounds first
    if kind in ("drink", "slim"):
        nominal = (0.01, h - 0.0007 - 0.011)
    else:
        nominal = (0.006, h - 0.006)
    breaks = [nominal[0] + b * (nominal[1] - nominal[0]) for b in wrap.v_breaks]
    if kind in ("drink", "slim"):
        prof, info = _drink_profile(rng, h, r, breaks)
    else:
        beads = (
            int(rng.integers(2, 6))
            if kind == "food" and rng.random() < 0.7
            else (int(rng.integers(0, 2)) if kind == "tuna" else 0)
        )
        prof, info = _food_profile(rng, h, r, beads, breaks)
    print_y = info["print_y"]
    segments = 48
    body = revolve(prof, segments)
    v = body.vertices
    m = prof.materials()[body.point]
    cols = np.empty((len(v), 3))
    spec = np.empty(len(v))
    cols[m == _METAL], spec[m == _METAL] = metal, mat.SPECULAR["metal"]
    pm = m == _PRINT
    uu = body.theta[pm] / (2 * np.pi)
    vv = (v[pm, 1] - nominal[0]) / (nominal[1] - nominal[0])
    cols[pm] = wrap(uu, np.clip(vv, 0, 1))
    paper = kind in ("food", "tuna") and len(wrap.blocks) > 0
    spec[pm] = mat.SPECULAR["paper"] if paper else 0.6
    b = MeshBuilder()
    b.add("body", v, body.faces, cols, spec, solid=revolved_sdf(prof.points()))
    if kind in ("drink", "slim"):
        # pull tab lying on the recessed lid
        lid_r, lid_y = info["lid_radius"], info["lid_y"]
        tv, tf, _ = rounded_box([0.0065, 0.0004, lid_r * 0.36], 0.0003, band=1)
        tv[:, 1] += lid_y + 0.0004
        tv[:, 2] += lid_r * 0.12
        b.add("tab", tv, tf, mat.shade(metal, 0.9), mat.SPECULAR["metal"])
    meta = {
        "kind": kind,
        "height": h,
        "radius": r,
        "print": [float(print_y[0]), float(print_y[1])],
        "segments": segments,
    }
    return b, meta

"""Procedural bottles: one revolved profile with base, body, shoulder, neck and cap.

Kinds: wine (punt, long neck, foil capsule), beer (crown cap), soda and water (PET with
grooves, support ring, screw cap), sauce (squat, wide flip-top cap) and jar-like (wide
mouth, metal lid). Labels (a front patch or a full wrap) are baked into vertex colours;
the body rings are placed on the label's edges so they stay sharp. Height 0.15-0.33 m.
"""

from __future__ import annotations

import numpy as np

from cass.shapes import materials as mat
from cass.shapes.builder import MeshBuilder
from cass.shapes.profiles import Profile, revolve

__all__ = ["generate", "HEIGHT"]

HEIGHT = (0.15, 0.33)  # metres, including the cap
_KINDS = ("wine", "beer", "soda", "water", "sauce", "jar")
_GLASS, _CAP, _FOIL = 0, 1, 2


def _params(rng: np.random.Generator, kind: str) -> dict:
    u = rng.uniform
    if kind == "wine":
        h = u(0.285, 0.325)
        burgundy = rng.random() < 0.4
        return dict(
            height=h,
            radius=u(0.034, 0.04),
            taper=u(0.97, 1.0),
            punt=u(0.01, 0.025),
            shoulder=h * (u(0.25, 0.32) if burgundy else u(0.1, 0.14)),
            shoulder_shape="smooth" if burgundy else "bordeaux",
            neck_r=u(0.0125, 0.015),
            neck=h * u(0.22, 0.28),
            cap="foil",
            cap_r=None,
            cap_h=u(0.04, 0.06),
        )
    if kind == "beer":
        h = u(0.2, 0.25)
        return dict(
            height=h,
            radius=u(0.028, 0.033),
            taper=1.0,
            punt=u(0.002, 0.006),
            shoulder=h * u(0.2, 0.28),
            shoulder_shape="smooth",
            neck_r=u(0.011, 0.013),
            neck=h * u(0.15, 0.22),
            cap="crown",
            cap_r=None,
            cap_h=u(0.005, 0.007),
        )
    if kind in ("soda", "water"):
        h = u(0.2, 0.32)
        r = 0.03 + (h - 0.2) / 0.12 * 0.014 + u(-0.002, 0.002)
        return dict(
            height=h,
            radius=r,
            taper=u(0.96, 1.02),
            punt=u(0.002, 0.005),
            shoulder=h * u(0.18, 0.26),
            shoulder_shape="cone",
            neck_r=u(0.0125, 0.014),
            neck=u(0.016, 0.022),
            cap="screw",
            cap_r=None,
            cap_h=u(0.012, 0.018),
        )
    if kind == "sauce":
        h = u(0.15, 0.22)
        r = u(0.026, 0.037)
        return dict(
            height=h,
            radius=r,
            taper=u(0.85, 1.0),
            punt=0.002,
            shoulder=h * u(0.1, 0.2),
            shoulder_shape="smooth",
            neck_r=u(0.011, 0.014),
            neck=u(0.006, 0.012),
            cap="flip",
            cap_r=r * u(0.62, 0.8),
            cap_h=u(0.022, 0.034),
        )
    h = u(0.15, 0.19)  # jar
    r = u(0.036, 0.05)
    return dict(
        height=h,
        radius=r,
        taper=1.0,
        punt=0.002,
        shoulder=u(0.01, 0.02),
        shoulder_shape="round",
        neck_r=r * u(0.72, 0.86),
        neck=u(0.004, 0.008),
        cap="lid",
        cap_r=None,
        cap_h=u(0.012, 0.02),
    )


def _colors(rng: np.random.Generator, kind: str) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Body colour, cap colour, body specular, cap specular."""
    if kind == "wine":
        glass = mat.pick(
            rng, str(rng.choice(["glass_green", "glass_brown", "glass_clear"], p=(0.5, 0.2, 0.3)))
        )
        foil = mat.vivid(rng) * 0.6 if rng.random() < 0.6 else mat.pick(rng, "gold")
        return glass, foil, mat.SPECULAR["glass"], 0.7
    if kind == "beer":
        glass = mat.pick(rng, str(rng.choice(["glass_brown", "glass_green"], p=(0.7, 0.3))))
        return glass, mat.pick(rng, "metal") if rng.random() < 0.5 else mat.vivid(rng), 0.9, 0.8
    if kind in ("soda", "water"):
        if kind == "water":
            body = mat.pick(rng, "pet")
        else:
            liquid = [(0.22, 0.08, 0.04), (0.9, 0.45, 0.05), (0.75, 0.85, 0.3), (0.6, 0.1, 0.15)]
            body = mat.jitter(rng, liquid[int(rng.integers(len(liquid)))], 0.04)
        cap = mat.vivid(rng) if rng.random() < 0.7 else mat.jitter(rng, (0.92, 0.92, 0.9))
        return body, cap, mat.SPECULAR["pet"], 0.35
    if kind == "sauce":
        body = mat.pick(rng, "sauce")
        cap = mat.vivid(rng) if rng.random() < 0.5 else mat.jitter(rng, (0.92, 0.92, 0.9))
        return body, cap, 0.5, 0.35
    body = mat.shade(mat.pick(rng, "jar_contents"), 0.9)
    cap = (
        mat.pick(rng, "gold")
        if rng.random() < 0.4
        else (mat.pick(rng, "metal") if rng.random() < 0.4 else mat.vivid(rng))
    )
    return body, cap, 0.85, 0.75


def generate(rng: np.random.Generator) -> tuple[MeshBuilder, dict]:
    """Draw one bottle.

    Args:
        rng: the instance's random generator.

    Returns:
        The filled :class:`MeshBuilder` and the generator parameters (``meta``).
    """
    kind = str(rng.choice(_KINDS, p=(0.22, 0.14, 0.2, 0.14, 0.15, 0.15)))
    p = _params(rng, kind)
    body_c, cap_c, spec_body, spec_cap = _colors(rng, kind)
    h, r = p["height"], p["radius"]
    r_top = r * p["taper"]
    rn = p["neck_r"]
    cap_r = (
        p["cap_r"]
        or rn + {"screw": 0.0015, "crown": 0.0018, "lid": 0.0022, "foil": 0.0005}[p["cap"]]
    )
    cap_h = p["cap_h"]
    y_cap = h - cap_h if p["cap"] != "foil" else h
    y_neck = y_cap - p["neck"] if p["cap"] != "foil" else h - p["neck"]
    y_sh = y_neck - p["shoulder"]
    bevel = min(r * rng.uniform(0.12, 0.3), 0.008)
    punt = p["punt"]

    # -- label on the body -----------------------------------------------------------------
    wrap = kind in ("soda", "water", "jar") or rng.random() < 0.2
    body_len = y_sh - bevel
    l0 = bevel + body_len * rng.uniform(0.12, 0.35)
    l1 = min(l0 + body_len * rng.uniform(0.35, 0.6), y_sh - 0.004)
    frac = 1.0 if wrap else rng.uniform(0.32, 0.45)
    has_label = rng.random() < 0.92
    circumference = 2 * np.pi * r * frac
    label = mat.random_label(rng, aspect=circumference / max(l1 - l0, 1e-3), wrap=wrap)
    if kind == "wine" and rng.random() < 0.6:
        label.background = mat.pick(rng, "paper")
    label_th = rng.uniform(0, 2 * np.pi)
    breaks = [l0, l1] + [l0 + b * (l1 - l0) for b in label.v_breaks] if has_label else []

    # -- profile ---------------------------------------------------------------------------
    prof = Profile(0.0, punt, _GLASS)
    prof.quad_to((r * 0.45, punt), (r * 0.65, 0.0), 3)
    prof.line_to(r - bevel, 0.0, 1)
    prof.quad_to((r, 0.0), (r, bevel), 3)
    # body, with optional PET grooves outside the label
    grooves = []
    if kind in ("soda", "water") and rng.random() < 0.8:
        depth, width = rng.uniform(0.001, 0.002), rng.uniform(0.003, 0.005)
        for zone in ((bevel + 0.01, l0 - 0.003), (l1 + 0.003, y_sh - 0.004)):
            n = int(min(rng.integers(1, 4), (zone[1] - zone[0]) // (width * 2.2)))
            for i in range(max(n, 0)):
                yc = zone[0] + (i + 0.75) * (zone[1] - zone[0]) / (n + 0.5)
                grooves.append((yc, depth, width))
    spacing = 0.018 if has_label else 0.012  # label edges add their own rings
    ys = np.linspace(bevel, y_sh, max(int(body_len / spacing), 3) + 1)
    for yc, _, w in grooves:
        ys = np.concatenate([ys, [yc - w / 2, yc, yc + w / 2]])
    ys = np.unique(ys)
    rs = r + (r_top - r) * (ys - bevel) / max(body_len, 1e-9)
    for yc, d, _ in grooves:
        rs[np.isclose(ys, yc)] -= d
    for y, rr in zip(ys[1:], rs[1:], strict=True):
        prof.line_to(rr, y, 1, breaks=breaks)
    # shoulder
    ds = y_neck - y_sh
    shape = p["shoulder_shape"]
    if shape == "bordeaux":
        c1, c2 = (r_top, y_sh + ds * 0.55), (rn + (r_top - rn) * 0.25, y_neck - ds * 0.1)
    elif shape == "cone":
        c1, c2 = (r_top, y_sh + ds * 0.25), (rn + (r_top - rn) * 0.45, y_neck - ds * 0.45)
    elif shape == "round":
        c1, c2 = (r_top, y_sh + ds * 0.8), (rn + (r_top - rn) * 0.5, y_neck)
    else:
        c1, c2 = (r_top, y_sh + ds * 0.45), (rn, y_neck - ds * 0.45)
    prof.curve_to(c1, c2, (rn, y_neck), 10 if shape != "round" else 5)
    # neck and finish
    cap = p["cap"]
    if cap == "foil":
        foil_y = h - p["cap_h"]
        prof.line_to(rn * 0.97, foil_y, 3)
        prof.set_material(_FOIL)
        prof.line_to(rn * 0.95, h - 0.006, 2)
        prof.quad_to((rn * 0.95 + 0.0022, h - 0.005), (rn * 0.95 + 0.0015, h - 0.002), 2)
        prof.quad_to((rn * 0.95 + 0.0012, h), (rn * 0.7, h), 2)
        prof.line_to(0.0, h, 2)
    else:
        if cap == "screw":
            ring_y = y_neck + (y_cap - y_neck) * 0.35
            prof.line_to(rn, ring_y, 1)
            prof.line_to(rn + 0.003, ring_y + 0.0005, 1)
            prof.line_to(rn + 0.003, ring_y + 0.0018, 1)
            prof.line_to(rn, ring_y + 0.0022, 1)
        prof.line_to(rn, y_cap, 2)
        prof.set_material(_CAP)
        cr = min(0.0015, cap_h * 0.2)
        if cap == "flip":
            prof.line_to(cap_r, y_cap, 2)
            prof.line_to(cap_r * 0.98, h - cap_h * 0.35, 3)
            prof.quad_to((cap_r * 0.95, h), (cap_r * 0.5, h), 3)
            prof.line_to(cap_r * 0.25, h, 1)
            prof.line_to(cap_r * 0.22, h + 0.0, 1)
            prof.line_to(0.0, h, 1)
        else:
            prof.line_to(cap_r, y_cap, 1)
            if cap == "crown":
                prof.line_to(cap_r * 0.92, h - 0.001, 2)
            else:
                prof.line_to(cap_r, h - cr, 3)
                prof.quad_to((cap_r, h), (cap_r - cr, h), 2)
            prof.line_to(0.0, h, 2)
    segments = 48
    body = revolve(prof, segments)
    v = body.vertices
    m = prof.materials()[body.point]
    cols = np.empty((len(v), 3))
    spec = np.empty(len(v))
    cols[m == _GLASS], spec[m == _GLASS] = body_c, spec_body
    cols[m == _FOIL], spec[m == _FOIL] = cap_c, 0.7
    cap_mask = m == _CAP
    cols[cap_mask], spec[cap_mask] = cap_c, spec_cap
    if cap in ("screw", "flip", "lid"):
        knurl = np.cos(body.theta[cap_mask] * segments / 2) > 0
        side = np.abs(v[cap_mask, 1] - (y_cap + h) / 2) < cap_h * 0.4
        cols[np.nonzero(cap_mask)[0][knurl & side]] *= 0.82
    if has_label:
        y = v[:, 1]
        on_body = (m == _GLASS) & (y >= l0) & (y <= l1)
        du = ((body.theta[on_body] - label_th) / (2 * np.pi) + 0.5) % 1.0 - 0.5
        uu = du / frac + 0.5
        inside = np.abs(du) <= frac / 2
        idx = np.nonzero(on_body)[0][inside]
        cols[idx] = label(uu[inside], (y[idx] - l0) / (l1 - l0))
        spec[idx] = mat.SPECULAR["paper"] if kind != "soda" else 0.45
    b = MeshBuilder()
    b.add("body", v, body.faces, cols, spec)
    meta = {
        "kind": kind,
        "height": h,
        "radius": r,
        "neck_radius": rn,
        "cap": cap,
        "label": "wrap" if wrap else "patch" if has_label else "none",
        "segments": segments,
    }
    return b, meta

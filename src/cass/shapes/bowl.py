"""Procedural bowls: a revolved open vessel with a foot ring, lip and inner wall.

Wall profiles: hemispherical, conical, flared (S-curve opening outwards), straight-sided
cereal bowl and shallow soup plate. Materials: glazed ceramic (plain, two-tone, rim band,
dotted or wavy decoration), plastic, or wood with grain. Width 0.12-0.25 m.
"""

from __future__ import annotations

import numpy as np

from cass.shapes import materials as mat
from cass.shapes.builder import MeshBuilder
from cass.shapes.profiles import Profile, revolve
from cass.shapes.vessel import add_vessel_wall

__all__ = ["generate", "WIDTH"]

WIDTH = (0.12, 0.25)  # metres, rim diameter
_KINDS = ("round", "conical", "flared", "cereal", "shallow")
_OUTER, _INNER, _LIP, _FOOT = 0, 1, 2, 3


def _wall(
    rng: np.random.Generator,
    kind: str,
    r_foot: float,
    y_foot: float,
    r_rim: float,
    y_rim: float,
    n: int,
):
    """Outer wall points ``(n, 2)`` from the top of the foot to the lip."""
    s = np.linspace(0.0, 1.0, n)
    dr, dy = r_rim - r_foot, y_rim - y_foot
    if kind == "conical":
        c1 = (r_foot + dr * 0.25, y_foot + dy * 0.08)
        c2 = (r_foot + dr * 0.7, y_foot + dy * 0.7)
    elif kind == "flared":
        c1 = (r_foot + dr * 0.65, y_foot + dy * 0.1)
        c2 = (r_foot + dr * 0.75, y_foot + dy * 0.85)
    elif kind == "cereal":
        c1 = (r_foot + dr * 0.95, y_foot)
        c2 = (r_rim - dr * 0.02, y_foot + dy * 0.35)
    elif kind == "shallow":
        c1 = (r_foot + dr * 0.5, y_foot)
        c2 = (r_foot + dr * 0.9, y_foot + dy * 0.45)
    else:  # round: close to a quarter ellipse
        k = rng.uniform(0.45, 0.6)
        c1 = (r_foot + dr * k, y_foot)
        c2 = (r_rim, y_foot + dy * (1 - k))
    p0, p3 = np.array([r_foot, y_foot]), np.array([r_rim, y_rim])
    p1, p2 = np.asarray(c1), np.asarray(c2)
    t = s[:, None]
    return (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t**2 * p2 + t**3 * p3


def generate(rng: np.random.Generator) -> tuple[MeshBuilder, dict]:
    """Draw one bowl.

    Args:
        rng: the instance's random generator.

    Returns:
        The filled :class:`MeshBuilder` and the generator parameters (``meta``).
    """
    kind = str(rng.choice(_KINDS, p=(0.34, 0.18, 0.18, 0.18, 0.12)))
    width = rng.uniform(WIDTH[0] + 0.008, WIDTH[1] - 0.006)
    r_rim = width / 2
    depth_ratio = {
        "round": (0.38, 0.52),
        "conical": (0.33, 0.45),
        "flared": (0.3, 0.42),
        "cereal": (0.38, 0.5),
        "shallow": (0.2, 0.28),
    }[kind]
    height = width * rng.uniform(*depth_ratio)
    material = str(rng.choice(["ceramic", "plastic", "wood"], p=(0.68, 0.2, 0.12)))
    wall_t = rng.uniform(0.003, 0.0065) if material != "plastic" else rng.uniform(0.0022, 0.0035)
    r_foot = r_rim * rng.uniform(0.33, 0.5)
    foot_h = rng.uniform(0.004, 0.011) if rng.random() < 0.8 else 0.0015
    foot_w = rng.uniform(0.003, 0.007)
    recess = min(foot_h * rng.uniform(0.3, 0.8), foot_h - 0.0008)
    floor_y = foot_h + wall_t * rng.uniform(1.0, 1.6)

    # -- colours ---------------------------------------------------------------------------
    if material == "wood":
        base = mat.pick(rng, "wood")
        inner_c, spec = base, mat.SPECULAR["wood"]
    elif material == "plastic":
        base = mat.vivid(rng) if rng.random() < 0.7 else mat.pastel(rng)
        inner_c, spec = base, rng.uniform(0.25, 0.45)
    else:
        base = mat.pick(rng, "ceramic") if rng.random() < 0.7 else mat.vivid(rng)
        inner_c = base if rng.random() < 0.5 else mat.jitter(rng, (0.94, 0.93, 0.9), 0.02)
        spec = rng.uniform(0.5, 0.85)
    deco = "none"
    if material == "ceramic":
        deco = str(
            rng.choice(["none", "rim", "dots", "waves", "band"], p=(0.35, 0.2, 0.15, 0.15, 0.15))
        )
    deco_c = mat.vivid(rng) if rng.random() < 0.7 else mat.shade(base, 0.4)
    lip_c = deco_c if deco == "rim" else base
    foot_c = (
        mat.jitter(rng, (0.78, 0.72, 0.62), 0.03) if material == "ceramic" else mat.shade(base, 0.9)
    )

    # -- profile ---------------------------------------------------------------------------
    prof = Profile(0.0, recess, _FOOT)
    prof.line_to(r_foot - foot_w, recess, 3)
    prof.line_to(r_foot - foot_w * 0.8, 0.0, 1)
    prof.line_to(r_foot - foot_w * 0.2, 0.0, 1)
    prof.set_material(_OUTER)
    prof.line_to(r_foot, foot_h, 2)
    wall = _wall(rng, kind, r_foot, foot_h, r_rim - wall_t / 2, height - wall_t / 2, 13)
    band_y = None
    breaks = []
    if deco == "band":
        band_y = (foot_h + (height - foot_h) * rng.uniform(0.45, 0.6), rng.uniform(0.006, 0.014))
        breaks = [band_y[0], band_y[0] + band_y[1]]
    add_vessel_wall(
        prof,
        wall,
        wall_t,
        floor_y,
        inner_material=_INNER,
        lip_material=_LIP,
        breaks=breaks,
        fillet=rng.uniform(0.004, 0.012),
        floor_steps=4,
    )
    segments = 56
    body = revolve(prof, segments)
    m = prof.materials()[body.point]
    v = body.vertices
    r = np.hypot(v[:, 0], v[:, 2])
    cols = np.empty((len(v), 3))
    cols[m == _INNER] = inner_c
    cols[m == _LIP] = lip_c
    cols[m == _FOOT] = foot_c
    outer = m == _OUTER
    oc = np.broadcast_to(base, (outer.sum(), 3)).copy()
    th, yo = body.theta[outer], v[outer, 1]
    if deco == "dots":
        k = int(rng.integers(8, 16))
        yc = foot_h + (height - foot_h) * rng.uniform(0.5, 0.7)
        dot = (np.cos(k * th) > 0.75) & (np.abs(yo - yc) < 0.012)
        oc[dot] = deco_c
    elif deco == "waves":
        k = int(rng.integers(4, 9))
        yc = foot_h + (height - foot_h) * rng.uniform(0.5, 0.7)
        wave = np.abs(yo - yc - 0.01 * np.sin(k * th)) < 0.006
        oc[wave] = deco_c
    elif deco == "band":
        oc[(yo >= band_y[0]) & (yo <= band_y[0] + band_y[1])] = deco_c
    cols[outer] = oc
    if material == "wood":
        # growth rings: concentric around an axis through the block the bowl was turned from
        grain = np.sin(r * rng.uniform(180, 320) + 0.6 * np.sin(body.theta * 3) + v[:, 1] * 40)
        cols *= (1.0 + 0.12 * grain)[:, None]
    b = MeshBuilder()
    b.add("body", v, body.faces, cols, spec)
    meta = {
        "kind": kind,
        "material": material,
        "decoration": deco,
        "width": width,
        "height": height,
        "wall": wall_t,
        "foot_radius": r_foot,
        "segments": segments,
    }
    return b, meta

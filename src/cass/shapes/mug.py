"""Procedural mugs: an open revolved body with an inner wall, and a swept handle on +x.

Body kinds: straight cylinder, tapered (wider or narrower top), barrel, bell (flared lip),
tea cup and tall latte mug. Handles: round "C", squarish "D" and "ear" (wider at the top),
elliptic cross-section, attached inside the wall thickness. Handle vertices are labelled
``PART_HANDLE``. Sizes: 0.07-0.13 m tall, 0.10-0.16 m wide including the handle.
"""

from __future__ import annotations

import numpy as np

from cass.shapes import materials as mat
from cass.shapes.builder import MeshBuilder
from cass.shapes.mesh import PART_HANDLE
from cass.shapes.primitives import tube
from cass.shapes.profiles import Profile, revolve
from cass.shapes.solids import revolved_sdf
from cass.shapes.vessel import add_vessel_wall

__all__ = ["generate", "HEIGHT", "WIDTH"]

HEIGHT = (0.07, 0.13)  # metres, body height
WIDTH = (0.10, 0.16)  # metres, x extent including the handle

_KINDS = ("cylinder", "tapered", "barrel", "bell", "cup", "tall")
_KIND_P = (0.3, 0.2, 0.12, 0.12, 0.12, 0.14)
_OUTER, _INNER, _LIP, _FOOT = 0, 1, 2, 3


def _radius_fn(rng: np.random.Generator, kind: str, r: float):
    """Outer radius as a function of the relative height t in [0, 1]."""
    if kind == "tapered":
        top = r * (rng.uniform(1.08, 1.3) if rng.random() < 0.75 else rng.uniform(0.82, 0.93))
        return lambda t: r + (top - r) * t
    if kind == "barrel":
        bulge = rng.uniform(0.06, 0.14)
        return lambda t: r * (1 + bulge * np.sin(np.pi * t) - 0.03)
    if kind == "bell":
        flare = rng.uniform(0.12, 0.3)
        return lambda t: r * (1 + flare * t**3)
    if kind == "cup":
        top = r * rng.uniform(1.35, 1.6)
        return lambda t: r + (top - r) * np.sqrt(np.clip(t, 0, 1))
    return lambda t: np.full_like(np.asarray(t, float), r)


def _body_params(rng: np.random.Generator, kind: str) -> tuple[float, float]:
    if kind == "cup":
        return rng.uniform(0.07, 0.08), rng.uniform(0.027, 0.032)
    if kind == "tall":
        return rng.uniform(0.115, 0.13), rng.uniform(0.036, 0.042)
    return rng.uniform(0.08, 0.115), rng.uniform(0.036, 0.047)


def generate(rng: np.random.Generator) -> tuple[MeshBuilder, dict]:
    """Draw one mug.

    Args:
        rng: the instance's random generator.

    Returns:
        The filled :class:`MeshBuilder` and the generator parameters (``meta``).
    """
    kind = str(rng.choice(_KINDS, p=_KIND_P))
    height, r0 = _body_params(rng, kind)
    radius = _radius_fn(rng, kind, r0)
    wall_t = rng.uniform(0.0032, 0.0058)
    floor_y = rng.uniform(0.006, 0.011)
    bevel = rng.uniform(0.0015, 0.004)
    recess = rng.uniform(0.0, 0.0015)

    # -- colours ---------------------------------------------------------------------------
    glaze = mat.pick(rng, "ceramic") if rng.random() < 0.65 else mat.vivid(rng)
    inner = glaze if rng.random() < 0.55 else np.array([0.94, 0.93, 0.9])
    enamel = rng.random() < 0.12
    lip = (
        mat.shade(glaze, 0.35)
        if enamel
        else (glaze if rng.random() < 0.8 else mat.pick(rng, "gold"))
    )
    if enamel:
        glaze, inner = np.array([0.93, 0.93, 0.9]), np.array([0.93, 0.93, 0.9])
        lip = np.array([0.12, 0.18, 0.4]) if rng.random() < 0.6 else np.array([0.1, 0.1, 0.1])
    spec = mat.SPECULAR["metal"] * 0.7 if enamel else rng.uniform(0.45, 0.85)
    pattern = str(
        rng.choice(
            ["solid", "dipped", "bands", "print", "speckle"], p=[0.36, 0.14, 0.14, 0.24, 0.12]
        )
    )
    second = mat.vivid(rng) if rng.random() < 0.6 else mat.pick(rng, "ceramic")
    breaks: list[float] = []
    dip_y = rng.uniform(0.3, 0.55) * height
    band_rows = []
    label = None
    if pattern == "dipped":
        breaks.append(dip_y)
    elif pattern == "bands":
        y = height * rng.uniform(0.55, 0.8)
        for _ in range(int(rng.integers(1, 4))):
            h = rng.uniform(0.004, 0.012)
            band_rows.append((y, y + h))
            breaks += [y, y + h]
            y -= h + rng.uniform(0.006, 0.015)
    elif pattern == "print":
        label = mat.random_label(rng, aspect=1.4, wrap=False, background=glaze)
        label.bands.clear()
        print_v = (height * rng.uniform(0.2, 0.3), height * rng.uniform(0.72, 0.85))
        print_u = rng.uniform(0.22, 0.32)  # fraction of the circumference, centred on -x
        span = print_v[1] - print_v[0]
        breaks += [print_v[0], print_v[1]] + [print_v[0] + v * span for v in label.v_breaks]

    # -- body profile ----------------------------------------------------------------------
    rb = float(radius(0.0))
    prof = Profile(0.0, recess, _FOOT)
    prof.line_to(rb - bevel - 0.003, recess, 2)
    prof.line_to(rb - bevel, 0.0, 1)
    prof.set_material(_OUTER)
    prof.quad_to((rb, 0.0), (float(radius(bevel / height)), bevel), 3)
    n_wall = 14
    ts = np.linspace(bevel / height, 1.0, n_wall)
    ys = ts * (height - wall_t / 2)
    ys[0] = bevel
    wall = np.stack([radius(ts), ys], axis=1)
    add_vessel_wall(
        prof,
        wall,
        wall_t,
        floor_y,
        inner_material=_INNER,
        lip_material=_LIP,
        lip_steps=6,
        breaks=breaks,
        fillet=rng.uniform(0.003, 0.008),
    )
    segments = 48
    body = revolve(prof, segments)
    m = prof.materials()[body.point]
    y = body.vertices[:, 1]
    cols = np.empty((len(m), 3))
    cols[m == _INNER] = inner
    cols[m == _LIP] = lip
    cols[m == _FOOT] = mat.shade(inner, 0.85) if not enamel else lip
    outer = m == _OUTER
    oc = np.broadcast_to(glaze, (outer.sum(), 3)).copy()
    yo = y[outer]
    if pattern == "dipped":
        oc[yo < dip_y] = second
    elif pattern == "bands":
        for a, b in band_rows:
            oc[(yo >= a) & (yo <= b)] = second
    elif pattern == "print":
        th = body.theta[outer]
        u = ((th - np.pi) / (2 * np.pi) + 0.5) % 1.0  # 0.5 at -x (facing away from handle)
        uu = (u - 0.5) / print_u + 0.5
        vv = (yo - print_v[0]) / (print_v[1] - print_v[0])
        inside = (np.abs(uu - 0.5) <= 0.5) & (vv >= 0) & (vv <= 1)
        oc[inside] = label(uu[inside], vv[inside])
    elif pattern == "speckle":
        oc *= mat.speckle(rng, len(oc), 0.12)[:, None]
        fleck = rng.random(len(oc)) < 0.05
        oc[fleck] *= 0.7
    cols[outer] = oc
    b = MeshBuilder()
    b.add("body", body.vertices, body.faces, cols, spec, solid=revolved_sdf(prof.points()))

    # -- handle ----------------------------------------------------------------------------
    handle_kind = str(rng.choice(["C", "D", "ear"], p=[0.45, 0.35, 0.2]))
    exponent = {
        "C": rng.uniform(2.0, 2.6),
        "D": rng.uniform(3.2, 5.0),
        "ear": rng.uniform(2.0, 2.8),
    }[handle_kind]
    skew = rng.uniform(0.25, 0.5) if handle_kind == "ear" else rng.uniform(-0.08, 0.12)
    y_top = height * rng.uniform(0.68, 0.86)
    y_bot = height * rng.uniform(0.14, 0.34)
    if y_top - y_bot < 0.04:
        y_bot = max(height * 0.1, y_top - 0.04)
    a = rng.uniform(0.003, 0.0055)  # in-plane half thickness
    bz = rng.uniform(max(a, 0.0045), 0.009)  # half width along z
    inset = 0.55 * wall_t
    x_top = float(radius(y_top / height)) - inset
    x_bot = float(radius(y_bot / height)) - inset
    r_max = float(np.max(radius(np.linspace(0, 1, 50))))
    target_w = rng.uniform(
        max(WIDTH[0] + 0.004, 2 * r_max + 0.024), min(WIDTH[1] - 0.004, 2 * r_max + 0.05)
    )
    s = np.linspace(0.0, 1.0, 30)
    t = np.pi * (1 - np.cos(np.pi * s)) / 2  # denser near the attachments
    yc, hh = (y_top + y_bot) / 2, (y_top - y_bot) / 2
    hy = yc + hh * np.cos(t)
    bulge = np.sin(t) ** (2.0 / exponent) * (1 + skew * np.cos(t))
    bulge /= bulge.max()
    base_x = x_top + (x_bot - x_top) * (1 - np.cos(t)) / 2
    taper = 1.0 + rng.uniform(-0.1, 0.2) * np.cos(t)

    def handle(reach: float):
        path = np.stack([base_x + reach * bulge, hy, np.zeros_like(hy)], axis=1)
        tang = np.gradient(path, axis=0)
        tang /= np.linalg.norm(tang, axis=1, keepdims=True)
        normal = np.stack([-tang[:, 1], tang[:, 0], np.zeros_like(hy)], axis=1)
        outer = float(np.max(path[:, 0] + a * taper * np.abs(normal[:, 0])))
        return path, normal, outer

    # reach so that the box from the body's -x side to the handle's outside is target_w
    reach = max(target_w - r_max - max(x_top, x_bot) - a, 0.012)
    for _ in range(3):
        path, normal, outer = handle(reach)
        reach = max(reach + (target_w - r_max) - outer, 0.012)
    path, normal, _ = handle(reach)
    binormal = np.tile([0.0, 0.0, 1.0], (len(hy), 1))
    hv, hf = tube(path, normal, binormal, a * taper, bz * taper, segments=12)
    handle_color = glaze if rng.random() < 0.85 or enamel else second
    b.add("handle", hv, hf, handle_color, spec, part=PART_HANDLE)
    meta = {
        "kind": kind,
        "pattern": pattern,
        "height": height,
        "radius_bottom": rb,
        "radius_max": r_max,
        "wall": wall_t,
        "handle": handle_kind,
        "handle_reach": reach,
        "segments": segments,
    }
    return b, meta

"""Procedural distractor objects for scenes (category ``"distractor"``, class id 0 in metas).

Kinds: printed boxes, books, balls, tubes and cylinders (some lying down), ring-stacker
and cone toys, tori, and smooth irregular blobs (stones, fruit, plush). They share the
:class:`Shape` record and a y-up, box-centred frame, sizes 0.03-0.3 m.
"""

from __future__ import annotations

import numpy as np

from cass.shapes import materials as mat
from cass.shapes.builder import MeshBuilder
from cass.shapes.primitives import icosphere, rounded_box
from cass.shapes.profiles import Profile, revolve
from cass.shapes.solids import revolved_sdf

__all__ = ["generate", "KINDS"]

KINDS = ("box", "book", "ball", "tube", "toy", "torus", "blob")
_KIND_P = (0.2, 0.14, 0.14, 0.14, 0.14, 0.08, 0.16)


def _box(rng: np.random.Generator, b: MeshBuilder) -> dict:
    u = rng.uniform
    half = np.array([u(0.025, 0.11), u(0.04, 0.15), u(0.02, 0.05)])
    if rng.random() < 0.35:  # lying flat
        half = half[[0, 2, 1]]
    label = mat.random_label(rng, aspect=half[0] / half[1], wrap=False)
    breaks_y = [-half[1] + 2 * half[1] * v for v in label.v_breaks]
    v, f, flat = rounded_box(
        half, u(0.0005, 0.003), band=1, divisions=(8, 8, 2), breaks=((), breaks_y, ())
    )
    cols = np.broadcast_to(label.background, (len(v), 3)).copy()
    front = np.abs(flat[:, 2]) >= half[2] - 1e-9
    uu = (flat[front, 0] / half[0] + 1) / 2
    vv = (flat[front, 1] / half[1] + 1) / 2
    cols[front] = label(uu * 0.9 + 0.05, vv)
    b.add("box", v, f, cols, mat.SPECULAR["paper"] + 0.1)
    return {"size": 2 * half}


def _book(rng: np.random.Generator, b: MeshBuilder) -> dict:
    u = rng.uniform
    half = np.array([u(0.06, 0.12), u(0.007, 0.025), u(0.045, 0.085)])
    cover_t = 0.0015
    tx0, tx1 = half[0] * 0.1 - half[0] * 0.5, half[0] * 0.1 + half[0] * 0.5
    v, f, flat = rounded_box(
        half,
        0.001,
        band=1,
        divisions=(3, 1, 3),
        breaks=(
            (-half[0] + 0.004, tx0, tx1),
            (-half[1] + cover_t, half[1] - cover_t),
            (-half[2] * 0.5, half[2] * 0.5),
        ),
    )
    cover = mat.vivid(rng) if rng.random() < 0.7 else mat.shade(mat.vivid(rng), 0.5)
    page = mat.pick(rng, "paper")
    cols = np.broadcast_to(cover, (len(v), 3)).copy()
    side = (np.abs(flat[:, 1]) < half[1] - cover_t) & (flat[:, 0] > -half[0] + 0.004)
    cols[side] = page
    top = flat[:, 1] >= half[1] - 1e-9
    title = top & (np.abs(flat[:, 2]) < half[2] * 0.5) & (flat[:, 0] > tx0) & (flat[:, 0] < tx1)
    cols[title] = mat.shade(cover, 1.6) if cover.mean() < 0.5 else mat.shade(cover, 0.4)
    b.add("book", v, f, cols, 0.25)
    return {"size": 2 * half}


def _ball(rng: np.random.Generator, b: MeshBuilder) -> dict:
    r = rng.uniform(0.03, 0.11)
    v, f = icosphere(3)
    style = str(rng.choice(["solid", "beach", "tennis", "stripes"]))
    c0, c1 = mat.vivid(rng), mat.vivid(rng)
    if style == "beach":
        seg = np.floor((np.arctan2(v[:, 2], v[:, 0]) + np.pi) / (2 * np.pi) * 6).astype(int) % 2
        cols = np.where(seg[:, None] == 1, c0, np.array([0.95, 0.95, 0.93]))
    elif style == "tennis":
        r = rng.uniform(0.032, 0.036)
        seam = np.abs(v[:, 1] - 0.55 * np.sin(2 * np.arctan2(v[:, 2], v[:, 0]))) < 0.08
        cols = np.where(
            seam[:, None], np.array([0.95, 0.95, 0.9]), mat.jitter(rng, (0.8, 0.9, 0.2))
        )
    elif style == "stripes":
        cols = np.where(mat.stripes(v[:, 1] + 1, 0.4)[:, None], c0, c1)
    else:
        cols = np.broadcast_to(c0, (len(v), 3))
    b.add("ball", v * r, f, cols, 0.5 if style != "tennis" else 0.05)
    return {"radius": r, "style": style}


def _tube(rng: np.random.Generator, b: MeshBuilder) -> dict:
    u = rng.uniform
    r, h = u(0.012, 0.05), u(0.04, 0.25)
    hollow = rng.random() < 0.5
    if hollow:
        t = u(0.0015, min(0.006, r * 0.3))
        prof = np.array([[r - t, 0.0], [r, 0.0], [r, h], [r - t, h]])
        rev = revolve(prof, 40, loop=True)
    else:
        bev = min(r * 0.2, 0.003)
        p = Profile(0.0, 0.0).line_to(r - bev, 0.0).line_to(r, bev).line_to(r, h - bev, 2)
        p.line_to(r - bev, h).line_to(0.0, h)
        rev = revolve(p, 40)
    c = (
        mat.vivid(rng)
        if rng.random() < 0.6
        else mat.pick(rng, str(rng.choice(["wood", "metal", "paper"])))
    )
    v = rev.vertices - np.array([0.0, h / 2, 0.0])
    cols = (
        np.where(mat.stripes(v[:, 1], u(0.02, 0.06), u(0.2, 0.5))[:, None], c, mat.shade(c, 0.7))
        if (rng.random() < 0.3)
        else np.broadcast_to(c, (len(v), 3))
    )
    lying = rng.random() < 0.5 and h > 2 * r
    if lying:
        v = v[:, [1, 0, 2]] * np.array([1.0, -1.0, 1.0])
    b.add("tube", v, rev.faces, cols, 0.4)
    return {"radius": r, "length": h, "hollow": hollow, "lying": lying}


def _toy(rng: np.random.Generator, b: MeshBuilder) -> dict:
    u = rng.uniform
    if rng.random() < 0.5:
        # ring stacker: a post and rings of decreasing size
        n = int(rng.integers(3, 6))
        r0 = u(0.03, 0.05)
        y = 0.0
        for i in range(n):
            rr = r0 * (1 - 0.14 * i)
            th = u(0.012, 0.02)
            circ = np.linspace(-np.pi / 2, np.pi / 2, 7)
            outer = np.stack(
                [rr - th / 2 + th / 2 * np.cos(circ), y + th / 2 + th / 2 * np.sin(circ)], 1
            )
            prof = np.vstack([[[0.0, y]], outer, [[0.0, y + th]]])
            rev = revolve(prof, 32)
            b.add(
                f"ring{i}", rev.vertices, rev.faces, mat.vivid(rng), 0.5, solid=revolved_sdf(prof)
            )
            y += th * 0.97
        top = icosphere(2)
        rs = r0 * 0.35
        b.add("top", top[0] * rs + np.array([0.0, y + rs * 0.8, 0.0]), top[1], mat.vivid(rng), 0.5)
        return {"toy": "stacker", "rings": n}
    # cone with a ball on top (traffic cone / toy figure)
    r, h = u(0.02, 0.06), u(0.06, 0.2)
    p = Profile(0.0, 0.0).line_to(r * 1.3, 0.0).line_to(r * 1.3, 0.004).line_to(r, 0.004)
    p.line_to(r * 0.25, h, 6).line_to(0.0, h)
    rev = revolve(p, 36)
    c = mat.vivid(rng)
    stripes = mat.stripes(rev.vertices[:, 1], h / 3, 0.3, 0.5)
    cols = np.where(stripes[:, None], np.array([0.95, 0.95, 0.95]), c)
    b.add("cone", rev.vertices, rev.faces, cols, 0.4, solid=revolved_sdf(p.points()))
    if rng.random() < 0.6:
        s = icosphere(2)
        rs = r * u(0.4, 0.7)
        b.add("head", s[0] * rs + np.array([0.0, h + rs * 0.7, 0.0]), s[1], mat.vivid(rng), 0.5)
    return {"toy": "cone", "radius": r, "height": h}


def _torus(rng: np.random.Generator, b: MeshBuilder) -> dict:
    big, small = rng.uniform(0.025, 0.08), rng.uniform(0.006, 0.02)
    a = np.linspace(0, 2 * np.pi, 20, endpoint=False)
    prof = np.stack([big + small * np.cos(a), small * np.sin(a) * rng.uniform(0.7, 1.0)], 1)
    rev = revolve(prof, 40, loop=True)
    b.add("torus", rev.vertices, rev.faces, mat.vivid(rng), 0.5)
    return {"radius": big, "tube": small}


def _blob(rng: np.random.Generator, b: MeshBuilder) -> dict:
    v, f = icosphere(3)
    k = 6
    freq = rng.normal(size=(k, 3)) * rng.uniform(1.0, 2.5)
    phase = rng.uniform(0, 2 * np.pi, k)
    amp = rng.uniform(0.03, 0.12, k)
    r = 1.0 + (amp[None, :] * np.sin(v @ freq.T + phase[None, :])).sum(1)
    scale = rng.uniform(0.02, 0.07, 3)
    scale[1] *= rng.uniform(0.5, 1.0)
    pts = v * r[:, None] * scale
    style = str(rng.choice(["stone", "fruit", "plush"]))
    if style == "stone":
        base = mat.jitter(rng, (0.5, 0.48, 0.45), 0.1)
        cols = base * mat.speckle(rng, len(v), 0.15)[:, None]
        spec = 0.1
    elif style == "fruit":
        base = mat.jitter(
            rng, [(0.8, 0.15, 0.1), (0.9, 0.6, 0.1), (0.4, 0.7, 0.2)][int(rng.integers(3))], 0.05
        )
        cols = base * (1 + 0.1 * np.sin(v[:, 1] * 9))[:, None]
        spec = 0.6
    else:
        base = mat.pastel(rng)
        cols = np.broadcast_to(base, (len(v), 3))
        spec = 0.05
    b.add("blob", pts, f, cols, spec)
    return {"style": style}


_MAKERS = {
    "box": _box,
    "book": _book,
    "ball": _ball,
    "tube": _tube,
    "toy": _toy,
    "torus": _torus,
    "blob": _blob,
}


def generate(rng: np.random.Generator, kind: str | None = None) -> tuple[MeshBuilder, dict]:
    """Draw one distractor.

    Args:
        rng: the instance's random generator.
        kind: one of :data:`KINDS`; drawn from ``rng`` when omitted.

    Returns:
        The filled :class:`MeshBuilder` and the generator parameters (``meta``).
    """
    chosen = str(rng.choice(KINDS, p=_KIND_P))
    kind = kind or chosen
    b = MeshBuilder()
    meta = {"kind": kind, **_MAKERS[kind](rng, b)}
    return b, meta

"""Colours, palettes and procedural textures that generators bake into vertex colours.

Everything here is a pure function of a ``numpy.random.Generator`` (drawing a design) or of
surface coordinates (evaluating it), so shapes stay reproducible from their seed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "PALETTES",
    "SPECULAR",
    "hsv",
    "pick",
    "vivid",
    "pastel",
    "jitter",
    "shade",
    "LabelDesign",
    "random_label",
    "speckle",
    "stripes",
    "category_color",
]

# Albedos in linear-ish RGB [0, 1]. Each generator picks from the palettes that suit it.
PALETTES: dict[str, tuple[tuple[float, float, float], ...]] = {
    "glass_green": ((0.10, 0.28, 0.12), (0.18, 0.36, 0.16), (0.06, 0.16, 0.08)),
    "glass_brown": ((0.32, 0.16, 0.05), (0.22, 0.10, 0.03), (0.40, 0.22, 0.08)),
    "glass_clear": ((0.78, 0.85, 0.84), (0.70, 0.80, 0.82), (0.82, 0.86, 0.80)),
    "glass_blue": ((0.12, 0.22, 0.50), (0.20, 0.35, 0.60)),
    "pet": ((0.74, 0.84, 0.86), (0.55, 0.75, 0.62), (0.62, 0.78, 0.90), (0.80, 0.82, 0.84)),
    "sauce": (
        (0.70, 0.08, 0.05),
        (0.85, 0.65, 0.10),
        (0.30, 0.14, 0.06),
        (0.90, 0.88, 0.80),
        (0.35, 0.55, 0.15),
        (0.95, 0.45, 0.10),
    ),
    "jar_contents": (
        (0.55, 0.05, 0.10),
        (0.80, 0.50, 0.10),
        (0.35, 0.45, 0.12),
        (0.75, 0.25, 0.10),
        (0.25, 0.12, 0.25),
        (0.85, 0.78, 0.55),
    ),
    "ceramic": (
        (0.93, 0.93, 0.90),
        (0.96, 0.95, 0.92),
        (0.15, 0.15, 0.17),
        (0.80, 0.20, 0.15),
        (0.20, 0.35, 0.65),
        (0.30, 0.55, 0.40),
        (0.90, 0.75, 0.30),
        (0.60, 0.75, 0.85),
        (0.85, 0.55, 0.60),
        (0.45, 0.30, 0.22),
        (0.55, 0.55, 0.58),
    ),
    "metal": ((0.78, 0.78, 0.80), (0.70, 0.71, 0.74), (0.85, 0.82, 0.72), (0.62, 0.62, 0.64)),
    "gold": ((0.80, 0.65, 0.30), (0.72, 0.55, 0.25)),
    "laptop": (
        (0.78, 0.79, 0.80),
        (0.62, 0.63, 0.66),
        (0.30, 0.31, 0.33),
        (0.08, 0.08, 0.09),
        (0.14, 0.14, 0.16),
        (0.90, 0.90, 0.88),
        (0.85, 0.72, 0.66),
        (0.20, 0.28, 0.45),
    ),
    "camera": ((0.05, 0.05, 0.05), (0.09, 0.09, 0.10), (0.13, 0.13, 0.14), (0.18, 0.18, 0.19)),
    "camera_accent": (
        (0.75, 0.75, 0.77),
        (0.60, 0.10, 0.08),
        (0.55, 0.45, 0.35),
        (0.90, 0.90, 0.88),
    ),
    "wood": ((0.55, 0.36, 0.20), (0.65, 0.45, 0.26), (0.42, 0.26, 0.14), (0.72, 0.55, 0.36)),
    "paper": ((0.93, 0.91, 0.84), (0.96, 0.95, 0.92), (0.90, 0.86, 0.76)),
}

# Default specular strength per kind of surface.
SPECULAR = {
    "glass": 0.9,
    "pet": 0.75,
    "ceramic": 0.6,
    "plastic": 0.4,
    "metal": 0.85,
    "paper": 0.12,
    "rubber": 0.08,
    "screen": 0.95,
    "wood": 0.2,
    "matte": 0.2,
}


def hsv(h, s, v) -> np.ndarray:
    """HSV (each in [0, 1], broadcastable) to RGB ``(..., 3)``."""
    h, s, v = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (h, s, v)))
    i = np.floor(h * 6.0) % 6
    f = h * 6.0 - np.floor(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    table = np.stack(
        [
            np.stack([v, t, p], -1),
            np.stack([q, v, p], -1),
            np.stack([p, v, t], -1),
            np.stack([p, q, v], -1),
            np.stack([t, p, v], -1),
            np.stack([v, p, q], -1),
        ]
    )
    return np.take_along_axis(table, i.astype(np.int64)[None, ..., None], axis=0)[0]


def jitter(rng: np.random.Generator, color, amount: float = 0.04) -> np.ndarray:
    """``(3,)`` ``color`` with small random per-channel changes, clipped to [0, 1]."""
    c = np.asarray(color, dtype=np.float64)
    return np.clip(c + rng.uniform(-amount, amount, 3), 0.0, 1.0)


def pick(rng: np.random.Generator, palette: str, amount: float = 0.03) -> np.ndarray:
    """A jittered ``(3,)`` colour drawn from ``PALETTES[palette]``."""
    options = PALETTES[palette]
    return jitter(rng, options[int(rng.integers(len(options)))], amount)


def vivid(rng: np.random.Generator) -> np.ndarray:
    """A saturated ``(3,)`` colour of random hue."""
    return hsv(rng.random(), rng.uniform(0.55, 0.95), rng.uniform(0.45, 0.95))


def pastel(rng: np.random.Generator) -> np.ndarray:
    """A light, desaturated ``(3,)`` colour of random hue."""
    return hsv(rng.random(), rng.uniform(0.12, 0.4), rng.uniform(0.8, 0.97))


def shade(color, factor: float) -> np.ndarray:
    """``(3,)`` ``color`` darkened (``factor < 1``) or lightened towards white (``> 1``)."""
    c = np.asarray(color, dtype=np.float64)
    if factor <= 1:
        return c * factor
    return c + (1 - c) * min(factor - 1, 1.0)


def speckle(rng: np.random.Generator, n: int, amount: float = 0.06) -> np.ndarray:
    """``(n,)`` multiplicative brightness noise around 1 (stone, rubber, glaze flecks)."""
    return 1.0 + rng.uniform(-amount, amount, n)


def stripes(x, period: float, duty: float = 0.5, phase: float = 0.0) -> np.ndarray:
    """Boolean ``(...)`` mask of stripes along ``x``: true on a ``duty`` fraction of each period."""
    return ((np.asarray(x) / period + phase) % 1.0) < duty


@dataclass
class LabelDesign:
    """A printed label (soda can wrap, bottle label, mug print, book cover).

    Coordinates: ``u`` across the label, ``v`` up it, both in [0, 1] (``u`` wraps for
    labels that go all the way round). Rectangles and the logo ellipse are in (u, v).

    Attributes:
        background: ``(3,)`` base colour.
        bands: ``(v0, v1, color)`` full-width horizontal stripes.
        blocks: ``(u0, u1, v0, v1, color)`` rectangles (title panels, lines of "text").
        logo: ``(uc, vc, ru, rv, color)`` ellipses (logos, fruit, seals).
    """

    background: np.ndarray
    bands: list = field(default_factory=list)
    blocks: list = field(default_factory=list)
    logo: list = field(default_factory=list)

    def __call__(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Colours ``(N, 3)`` at label coordinates ``u (N,)``, ``v (N,)``."""
        u = np.asarray(u, dtype=np.float64) % 1.0
        v = np.asarray(v, dtype=np.float64)
        out = np.broadcast_to(self.background, (len(u), 3)).copy()
        for v0, v1, color in self.bands:
            out[(v >= v0) & (v <= v1)] = color
        for u0, u1, v0, v1, color in self.blocks:
            uu = (u - u0) % 1.0
            out[(uu <= (u1 - u0)) & (v >= v0) & (v <= v1)] = color
        for uc, vc, ru, rv, color in self.logo:
            du = (u - uc + 0.5) % 1.0 - 0.5
            out[(du / ru) ** 2 + ((v - vc) / rv) ** 2 <= 1.0] = color
        return out

    @property
    def v_breaks(self) -> list[float]:
        """Heights (in v) where the design changes: band and block edges, sorted.

        Generators put mesh rings on these heights so the printed edges stay sharp.
        """
        edges = {float(b) for v0, v1, _ in self.bands for b in (v0, v1)}
        edges |= {float(b) for _, _, v0, v1, _ in self.blocks for b in (v0, v1)}
        return sorted(e for e in edges if 0.0 < e < 1.0)


def random_label(
    rng: np.random.Generator, aspect: float = 3.0, wrap: bool = True, background=None
) -> LabelDesign:
    """Draw a label design.

    Args:
        rng: random generator.
        aspect: label width / height in metres (keeps the logo round).
        wrap: the label goes all round (repeat the title panel on the far side).
        background: ``(3,)`` base colour, drawn at random when omitted.
    """
    bg = (
        np.asarray(background, float)
        if background is not None
        else (vivid(rng) if rng.random() < 0.6 else pastel(rng))
    )
    light = float(bg.mean()) > 0.55
    ink = np.array([0.05, 0.05, 0.06]) if light else np.array([0.96, 0.96, 0.94])
    accent = vivid(rng)
    design = LabelDesign(background=bg)
    if rng.random() < 0.7:
        h = rng.uniform(0.08, 0.2)
        design.bands.append((0.0, h, accent))
        if rng.random() < 0.6:
            design.bands.append((1.0 - h * rng.uniform(0.5, 1.0), 1.0, accent))
    u_front = rng.random()
    copies = [u_front, u_front + 0.5] if wrap and rng.random() < 0.7 else [u_front]
    title_w = rng.uniform(0.18, 0.32) if wrap else rng.uniform(0.5, 0.85)
    tv0 = rng.uniform(0.4, 0.55)
    tv1 = tv0 + rng.uniform(0.16, 0.3)
    title_color = ink if rng.random() < 0.5 else shade(accent, 0.6)
    for u0 in copies:
        design.blocks.append((u0 - title_w / 2, u0 + title_w / 2, tv0, min(tv1, 0.9), title_color))
        v = tv0 - 0.05
        for _ in range(int(rng.integers(1, 3))):
            lh = rng.uniform(0.04, 0.07)
            if v - lh < 0.22:
                break
            x = u0 - title_w / 2
            while x < u0 + title_w / 2:
                w = rng.uniform(0.02, 0.07) * (title_w / 0.25)
                design.blocks.append((x, min(x + w, u0 + title_w / 2), v - lh, v, ink))
                x += w + 0.012
            v -= lh + 0.04
    if rng.random() < 0.6:
        rv = rng.uniform(0.1, 0.2)
        ru = rv / aspect
        uc = u_front + (title_w / 2 + ru * 1.3) * (1 if rng.random() < 0.5 else -1)
        design.logo.append((uc, rng.uniform(0.35, 0.7), ru, rv, vivid(rng)))
    return design


# Plausible colours for shapes whose source file has none (imported meshes).
_CATEGORY_PALETTES = {
    "bottle": ("glass_green", "glass_brown", "glass_clear", "pet", "sauce"),
    "bowl": ("ceramic", "wood"),
    "can": ("metal",),
    "mug": ("ceramic",),
    "laptop": ("laptop",),
    "camera": ("camera",),
}


def category_color(rng: np.random.Generator, category: str) -> np.ndarray:
    """A ``(3,)`` colour typical of ``category`` (vivid random for unknown categories)."""
    names = _CATEGORY_PALETTES.get(category)
    if names is None:
        return vivid(rng)
    return pick(rng, names[int(rng.integers(len(names)))])

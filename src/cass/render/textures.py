"""Procedural material textures for the scene's table, floor and walls (numpy + OpenCV).

Each generator returns a ``(S, S, 3)`` uint8 RGB albedo image drawn from the given random
generator; the renderer maps it planarly onto background meshes. Scenes pick from a fixed
bank of :data:`VARIANTS` textures per kind (the same in every process), so a renderer
uploads each texture once, and vary them further by tint and scale.
"""

from __future__ import annotations

import functools
import zlib

import cv2
import numpy as np

__all__ = [
    "wood",
    "tiles",
    "mottled",
    "stripes",
    "plain",
    "bank_texture",
    "random_texture",
    "VARIANTS",
]

VARIANTS = 24


def _smooth_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """``(size, size)`` float32 smooth noise in [0, 1] (bicubic upsampled random grid)."""
    grid = rng.random((cells, cells), dtype=np.float32)
    up = cv2.resize(grid, (size, size), interpolation=cv2.INTER_CUBIC)
    return np.clip(up, 0, 1)


def _mix(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    t = t[..., None]
    return np.clip((1 - t) * a + t * b, 0, 1)


def _to_u8(img: np.ndarray) -> np.ndarray:
    return np.rint(np.clip(img, 0, 1) * 255).astype(np.uint8)


def wood(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Wood grain: warped stripes along one axis in two browns."""
    base = rng.uniform([0.35, 0.2, 0.08], [0.75, 0.5, 0.3]).astype(np.float32)
    dark = base * rng.uniform(0.45, 0.75)
    y = np.linspace(0, 1, size, dtype=np.float32)[:, None]
    warp = _smooth_noise(rng, size, 6) * rng.uniform(2, 5)
    rings = 0.5 + 0.5 * np.sin(2 * np.pi * (y * rng.uniform(8, 20) + warp))
    fine = _smooth_noise(rng, size, 48) * 0.3
    return _to_u8(_mix(base, dark, np.clip(rings * 0.8 + fine, 0, 1)))


def tiles(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Square tiles with slightly varying shades and dark grout."""
    n = int(rng.integers(2, 6))
    base = rng.uniform(0.3, 0.9, 3).astype(np.float32)
    cell = size // n
    shade = rng.uniform(0.85, 1.1, (n, n)).astype(np.float32)
    img = np.repeat(np.repeat(shade, cell, 0), cell, 1)
    img = cv2.resize(img, (size, size), interpolation=cv2.INTER_NEAREST)[..., None] * base
    grout = max(size // 64, 1)
    idx = np.arange(size) % cell < grout
    img[idx, :] = base * 0.45
    img[:, idx] = base * 0.45
    return _to_u8(img)


def mottled(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Stone/laminate-like two-colour noise."""
    a = rng.uniform(0.2, 0.9, 3).astype(np.float32)
    b = np.clip(a * rng.uniform(0.6, 1.2, 3), 0, 1).astype(np.float32)
    t = 0.6 * _smooth_noise(rng, size, 8) + 0.4 * _smooth_noise(rng, size, 32)
    return _to_u8(_mix(a, b, t))


def stripes(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Wallpaper stripes."""
    a = rng.uniform(0.4, 0.95, 3).astype(np.float32)
    b = np.clip(a * rng.uniform(0.7, 0.95), 0, 1).astype(np.float32)
    x = np.linspace(0, 1, size, dtype=np.float32)[None, :]
    t = np.broadcast_to((np.sin(2 * np.pi * x * int(rng.integers(3, 10))) > 0), (size, size))
    return _to_u8(_mix(a, b, t.astype(np.float32)))


def plain(rng: np.random.Generator, size: int = 16) -> np.ndarray:
    """A uniform colour with faint noise."""
    a = rng.uniform(0.25, 0.9, 3).astype(np.float32)
    return _to_u8(a * (0.95 + 0.05 * _smooth_noise(rng, size, 4))[..., None])


TEXTURES = {"wood": wood, "tiles": tiles, "mottled": mottled, "stripes": stripes, "plain": plain}


@functools.lru_cache(maxsize=len(TEXTURES) * VARIANTS)
def bank_texture(kind: str, variant: int) -> np.ndarray:
    """Texture ``variant`` (0 .. VARIANTS-1) of ``kind``: a pure function of its arguments."""
    rng = np.random.default_rng([zlib.crc32(kind.encode()), variant])
    img = TEXTURES[kind](rng)
    img.flags.writeable = False
    return img


def random_texture(rng: np.random.Generator, kinds: tuple[str, ...]) -> tuple[str, np.ndarray]:
    """A bank texture of a kind drawn uniformly from ``kinds``.

    Returns:
        its cache key (``"texture/<kind>/<variant>"``) and the ``(S, S, 3)`` uint8 image.
    """
    kind = kinds[int(rng.integers(len(kinds)))]
    variant = int(rng.integers(VARIANTS))
    return f"texture/{kind}/{variant}", bank_texture(kind, variant)

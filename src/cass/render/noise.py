"""A structured-light / stereo depth-sensor noise model (numpy).

What real RGB-D sensors (Kinect, RealSense) do to depth, and what this model reproduces:

- axial noise growing with distance, ``sigma(z) = a + b (z - 0.4)^2`` metres (the form
  Nguyen et al. 2012 fitted for Kinect), plus a small grazing-angle term;
- a slight lateral jitter of depth discontinuities;
- missing pixels: at depth edges (shadowing of the projector), on grazing surfaces, on
  dark surfaces (little returned light), plus sparse random dropouts;
- millimetre quantisation happens when the map is written as uint16 millimetres.

Everything draws from the given generator, so a frame's noise is reproducible.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["DepthNoise", "apply_depth_noise", "incidence_from_depth", "gaussian_noise"]


@dataclass(frozen=True)
class DepthNoise:
    """Parameters of :func:`apply_depth_noise` (defaults: a RealSense-like sensor)."""

    sigma_base: float = 0.0012  # metres at 0.4 m
    sigma_quadratic: float = 0.0019  # metres per (metre - 0.4)^2
    sigma_grazing: float = 0.002  # extra metres at a 90-degree incidence
    edge_jump: float = 0.03  # metres: neighbours differing more than this form an edge
    edge_drop: float = 0.6  # probability of dropping a pixel on an edge
    edge_width: int = 2  # pixels of the edge band
    grazing_deg: float = 78.0  # surfaces seen more obliquely than this are dropped
    dark_threshold: float = 0.08  # mean intensity below which returns start to fail
    dark_drop: float = 0.5  # drop probability on the darkest pixels
    random_drop: float = 0.003  # sparse isolated dropouts
    lateral_px: float = 0.4  # std of the edge jitter, pixels


_BANK_SIZE = 1 << 22


@functools.lru_cache(maxsize=1)
def _gaussian_bank() -> np.ndarray:
    """4M standard-normal float32 values, the same in every process (fixed seed)."""
    return np.random.default_rng(20200614).standard_normal(_BANK_SIZE, dtype=np.float32)


def gaussian_noise(shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """Standard-normal float32 noise of ``shape``, about 10x faster than drawing it afresh.

    A random window of a fixed bank of normal samples: each frame gets independent-looking
    noise, reproducible from ``rng``. Frames of up to 4M values (e.g. 1280x1024x3).
    """
    n = int(np.prod(shape))
    if n > _BANK_SIZE:
        return rng.standard_normal(shape, dtype=np.float32)
    start = int(rng.integers(0, _BANK_SIZE - n + 1))
    return _gaussian_bank()[start : start + n].reshape(shape)


def incidence_from_depth(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """|cos| between the surface normal (from depth gradients) and the view ray, ``(H, W)``."""
    h, w = depth.shape
    d = depth.astype(np.float32)
    u = ((np.arange(w) - K[0, 2]) / K[0, 0]).astype(np.float32)
    v = ((np.arange(h) - K[1, 2]) / K[1, 1]).astype(np.float32)
    pts = np.stack(np.broadcast_arrays(u[None, :] * d, v[:, None] * d, d), -1)
    n = np.cross(np.gradient(pts, axis=1), np.gradient(pts, axis=0))
    dot = np.abs(np.einsum("hwc,hwc->hw", n, pts))
    norms = np.linalg.norm(n, axis=-1) * np.linalg.norm(pts, axis=-1)
    return np.where(norms > 0, dot / np.maximum(norms, 1e-20), 1.0).astype(np.float32)


def apply_depth_noise(
    depth: np.ndarray,
    color: np.ndarray,
    K: np.ndarray,
    rng: np.random.Generator,
    params: DepthNoise = DepthNoise(),
    incidence: np.ndarray | None = None,
) -> np.ndarray:
    """Corrupt a perfect metric depth map the way a real sensor would.

    Args:
        depth: ``(H, W)`` float metres, 0 = no surface.
        color: ``(H, W, 3)`` uint8 image (dark surfaces lose returns).
        K: ``(3, 3)`` intrinsics.
        rng: random generator.
        params: the noise parameters.
        incidence: optional ``(H, W)`` |cos| of the incidence angle (the renderer gives
            it); estimated from the depth gradients when missing.

    Returns:
        ``(H, W)`` float32 depth in metres with 0 where the sensor returns nothing.
    """
    d = depth.astype(np.float32)
    cos_inc = incidence_from_depth(d, K) if incidence is None else incidence.astype(np.float32)
    h, w = d.shape

    # lateral jitter: resample on a smoothly perturbed grid (nearest keeps edges crisp)
    if params.lateral_px > 0:
        field = rng.normal(0, params.lateral_px, (2, h // 8 + 1, w // 8 + 1)).astype(np.float32)
        gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        gx += cv2.resize(field[0], (w, h), interpolation=cv2.INTER_LINEAR)
        gy += cv2.resize(field[1], (w, h), interpolation=cv2.INTER_LINEAR)
        d = cv2.remap(d, gx, gy, cv2.INTER_NEAREST)
        cos_inc = cv2.remap(cos_inc, gx, gy, cv2.INTER_NEAREST)
    valid = d > 0

    sigma = params.sigma_base + params.sigma_quadratic * (d - 0.4) ** 2
    sigma += params.sigma_grazing * (1 - cos_inc)
    noisy = d + gaussian_noise(d.shape, rng) * sigma

    # depth edges: a band around large jumps between neighbours and around holes
    jump = np.zeros(d.shape, np.uint8)
    jump[:, 1:] |= np.abs(np.diff(d, axis=1)) > params.edge_jump
    jump[1:, :] |= np.abs(np.diff(d, axis=0)) > params.edge_jump
    kernel = np.ones((params.edge_width + 1, params.edge_width + 1), np.uint8)
    band = cv2.dilate(jump | ~valid, kernel).astype(bool)
    u1, u2 = rng.random((2, h, w), dtype=np.float32)
    drop = band & (u1 < params.edge_drop)
    drop |= cos_inc < np.cos(np.deg2rad(params.grazing_deg))
    intensity = cv2.cvtColor(color, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
    p_drop = params.dark_drop * np.clip(1 - intensity / params.dark_threshold, 0, 1)
    drop |= u2 < p_drop + params.random_drop
    return np.where(valid & ~drop, np.maximum(noisy, 0), 0).astype(np.float32)

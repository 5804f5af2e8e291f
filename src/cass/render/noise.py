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

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["DepthNoise", "apply_depth_noise"]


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


def _incidence_cos(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Cosine between the surface normal (from depth gradients) and the view ray, ``(H, W)``."""
    h, w = depth.shape
    u = (np.arange(w) - K[0, 2]) / K[0, 0]
    v = (np.arange(h) - K[1, 2]) / K[1, 1]
    pts = np.stack(np.broadcast_arrays(u[None, :] * depth, v[:, None] * depth, depth), -1)
    du = np.gradient(pts, axis=1)
    dv = np.gradient(pts, axis=0)
    n = np.cross(du, dv)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    ray = pts / np.maximum(np.linalg.norm(pts, axis=-1, keepdims=True), 1e-12)
    return np.abs(np.einsum("hwc,hwc->hw", n, ray))


def apply_depth_noise(
    depth: np.ndarray,
    color: np.ndarray,
    K: np.ndarray,
    rng: np.random.Generator,
    params: DepthNoise = DepthNoise(),
) -> np.ndarray:
    """Corrupt a perfect metric depth map the way a real sensor would.

    Args:
        depth: ``(H, W)`` float metres, 0 = no surface.
        color: ``(H, W, 3)`` uint8 image (dark surfaces lose returns).
        K: ``(3, 3)`` intrinsics.
        rng: random generator.
        params: the noise parameters.

    Returns:
        ``(H, W)`` float32 depth in metres with 0 where the sensor returns nothing.
    """
    d = depth.astype(np.float64)
    valid = d > 0
    h, w = d.shape

    # lateral jitter: resample the map on a smoothly perturbed grid (nearest, keeps edges crisp)
    if params.lateral_px > 0:
        field = rng.normal(0, params.lateral_px, (2, h // 8 + 1, w // 8 + 1)).astype(np.float32)
        dx = cv2.resize(field[0], (w, h), interpolation=cv2.INTER_CUBIC)
        dy = cv2.resize(field[1], (w, h), interpolation=cv2.INTER_CUBIC)
        gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        d = cv2.remap(d.astype(np.float32), gx + dx, gy + dy, cv2.INTER_NEAREST).astype(
            np.float64
        )
        valid = d > 0

    cos_inc = _incidence_cos(np.where(valid, d, 0), K)
    sigma = params.sigma_base + params.sigma_quadratic * (d - 0.4) ** 2
    sigma = sigma + params.sigma_grazing * (1 - cos_inc)
    noisy = d + rng.normal(0.0, 1.0, d.shape) * sigma

    drop = np.zeros_like(valid)
    # depth edges: a band around large jumps between neighbours
    jump = np.zeros_like(valid)
    jump[:, 1:] |= np.abs(np.diff(d, axis=1)) > params.edge_jump
    jump[1:, :] |= np.abs(np.diff(d, axis=0)) > params.edge_jump
    jump |= valid & ~cv2.erode(valid.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    if params.edge_width > 1:
        kernel = np.ones((params.edge_width, params.edge_width), np.uint8)
        jump = cv2.dilate(jump.astype(np.uint8), kernel).astype(bool)
    drop |= jump & (rng.random(d.shape) < params.edge_drop)
    # grazing surfaces
    drop |= cos_inc < np.cos(np.deg2rad(params.grazing_deg))
    # dark surfaces
    intensity = color.astype(np.float64).mean(-1) / 255.0
    p_dark = params.dark_drop * np.clip(1 - intensity / params.dark_threshold, 0, 1)
    drop |= rng.random(d.shape) < p_dark
    drop |= rng.random(d.shape) < params.random_drop

    out = np.where(valid & ~drop, noisy, 0.0)
    return np.maximum(out, 0).astype(np.float32)

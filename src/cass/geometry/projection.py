"""Pinhole camera with OpenCV intrinsics: projection and back-projection (numpy).

OpenCV convention: x right, y down, z forward; the centre of the top-left pixel is at
``(0, 0)``, so pixel ``(u, v)`` (column, row) sees the ray through ``((u-cx)/fx, (v-cy)/fy, 1)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cass.errors import InputError

__all__ = [
    "Intrinsics",
    "CAMERA_INTRINSICS",
    "REAL_INTRINSICS",
    "project",
    "backproject",
    "backproject_mask",
    "backproject_pixels",
]


@dataclass(frozen=True)
class Intrinsics:
    """OpenCV pinhole intrinsics and image size (pixels)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int = 640
    height: int = 480

    @property
    def K(self) -> np.ndarray:
        """``(3, 3)`` camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def parse(cls, text: str, width: int = 640, height: int = 480) -> Intrinsics:
        """Parse ``"camera"``, ``"real"`` or ``"fx,fy,cx,cy"`` (e.g. a ``--intrinsics`` value)."""
        key = text.strip().lower()
        if key in PRESETS:
            preset = PRESETS[key]
            return cls(preset.fx, preset.fy, preset.cx, preset.cy, width, height)
        try:
            fx, fy, cx, cy = (float(v) for v in key.split(","))
        except ValueError:
            raise InputError(
                f"intrinsics {text!r}: expected 'camera', 'real' or four numbers 'fx,fy,cx,cy'"
            ) from None
        if not (fx > 0 and fy > 0 and np.isfinite([cx, cy]).all()):
            raise InputError(f"intrinsics {text!r}: fx and fy must be positive, cx and cy finite")
        return cls(fx, fy, cx, cy, width, height)

    def as_text(self) -> str:
        """``"fx fy cx cy width height"``, the format of ``intrinsics.txt`` in our datasets."""
        return f"{self.fx!r} {self.fy!r} {self.cx!r} {self.cy!r} {self.width} {self.height}"


CAMERA_INTRINSICS = Intrinsics(577.5, 577.5, 319.5, 239.5)
REAL_INTRINSICS = Intrinsics(591.0125, 590.16775, 322.525, 244.11084)
PRESETS = {"camera": CAMERA_INTRINSICS, "real": REAL_INTRINSICS}


def project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Project camera-frame points ``(..., N, 3)`` to pixels ``(..., N, 2)`` (u, v)."""
    p = np.asarray(points, dtype=np.float64)
    uv = p[..., :2] / p[..., 2:3]
    return uv * np.array([K[0, 0], K[1, 1]]) + np.array([K[0, 2], K[1, 2]])


def backproject(depth: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None):
    """Back-project a metric depth map to camera-frame points.

    Args:
        depth: ``(H, W)`` depth in metres (z along the optical axis); 0 or non-finite = none.
        K: ``(3, 3)`` intrinsics.
        mask: optional ``(H, W)`` bool; only these pixels are used.

    Returns:
        points ``(N, 3)`` float64 and their pixel indices ``(N, 2)`` as (row, col).
    """
    depth = np.asarray(depth, dtype=np.float64)
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        valid &= mask
    rows, cols = np.nonzero(valid)
    return backproject_pixels(depth, K, rows, cols), np.stack([rows, cols], -1)


def backproject_pixels(
    depth: np.ndarray, K: np.ndarray, rows: np.ndarray, cols: np.ndarray
) -> np.ndarray:
    """The camera-frame points ``(N, 3)`` float64 of the pixels ``(rows[i], cols[i])``,
    ``(N,)`` each, whose depths (metres) are taken as valid."""
    z = np.asarray(depth[rows, cols], dtype=np.float64)
    x = (cols - K[0, 2]) * z / K[0, 0]
    y = (rows - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], -1)


def backproject_mask(depth: np.ndarray, K: np.ndarray, mask: np.ndarray):
    """:func:`backproject` of ``mask``'s pixels only, the same points in the same order,
    working inside the mask's box (a few of a frame's pixels, not all of them).

    Args:
        depth: ``(H, W)`` metres; K: ``(3, 3)``; mask: ``(H, W)`` bool.

    Returns:
        points ``(N, 3)`` float64 and their frame pixels ``(N, 2)`` (row, col).
    """
    mask = np.asarray(mask, dtype=bool)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return np.zeros((0, 3)), np.zeros((0, 2), np.int64)
    y0, y1, x0, x1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    box = np.asarray(depth[y0:y1, x0:x1], dtype=np.float64)
    valid = np.isfinite(box) & (box > 0) & mask[y0:y1, x0:x1]
    r, c = np.nonzero(valid)
    r, c = r + y0, c + x0
    return backproject_pixels(depth, K, r, c), np.stack([r, c], -1)

"""Reading a user's RGB and depth images, with errors that name the file."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from cass.errors import InputError

__all__ = ["read_rgb", "read_depth"]


def read_rgb(path: str | Path) -> np.ndarray:
    """An 8-bit colour image (PNG, JPEG, ...) as ``(H, W, 3)`` uint8 RGB (alpha dropped,
    grey expanded, 16-bit scaled to 8)."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"--rgb {p}: file not found")
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"--rgb {p}: not a readable image")
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    if img.dtype != np.uint8:
        raise InputError(f"--rgb {p}: expected an 8- or 16-bit image, got {img.dtype}")
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise InputError(f"--rgb {p}: expected a colour image, got shape {img.shape}")
    return np.ascontiguousarray(img[:, :, 2::-1])  # BGR(A) -> RGB


def read_depth(path: str | Path, depth_scale: float = 0.001) -> np.ndarray:
    """A depth image as ``(H, W)`` float32 metres: stored value x ``depth_scale``.

    Reads single-channel 16-bit or float PNG/TIFF, and ``.npy`` arrays. A NOCS CAMERA depth
    PNG (3 channels, depth in channels 1 and 2) is decoded as the NOCS code does.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"--depth {p}: file not found")
    if not (np.isfinite(depth_scale) and depth_scale > 0):
        raise InputError(f"--depth-scale {depth_scale}: expected a positive number")
    if p.suffix.lower() == ".npy":
        try:
            raw = np.load(p, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise InputError(f"--depth {p}: not a readable .npy array ({exc})") from None
    else:
        raw = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if raw is None:
            raise InputError(f"--depth {p}: not a readable image")
        if raw.ndim == 3 and raw.shape[2] == 3:
            from cass.datasets.encoding import depth_from_png

            return depth_from_png(raw, f"--depth {p}") * np.float32(depth_scale / 0.001)
    if raw.ndim != 2 or not np.issubdtype(raw.dtype, np.number):
        raise InputError(
            f"--depth {p}: expected a single-channel depth image, got {raw.dtype} {raw.shape}"
        )
    if raw.dtype == np.uint8:
        raise InputError(
            f"--depth {p}: 8-bit image; depth must be 16-bit integer or float (an 8-bit "
            "image is usually a visualisation, not a measurement)"
        )
    depth = raw.astype(np.float32) * np.float32(depth_scale)
    return np.nan_to_num(depth, nan=0.0, posinf=0.0, neginf=0.0)

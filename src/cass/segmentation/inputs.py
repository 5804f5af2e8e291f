"""The network's input: a frame resized to the training scale and normalised to 5 channels.

The same two functions prepare the training cache and every frame at inference, so both
see identical pixels. Channels: RGB with the mean/std of :mod:`cass.datasets.item` removed,
``log(depth) / depth_log_std`` (0 where depth is missing) and the depth validity (0/1).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from cass.datasets.item import RGB_MEAN, RGB_STD
from cass.errors import InputError, check_known_keys
from cass.inference.inputs import check_frame as check_rgbd

__all__ = ["InputConfig", "resize_frame", "normalize_input", "input_size_for", "check_frame"]


@dataclass(frozen=True)
class InputConfig:
    """Resolution and depth normalisation of the network input.

    Attributes:
        width, height: training input size; a frame of another size is resized to the
            same number of pixels, keeping its aspect ratio (:func:`input_size_for`).
        depth_log_std: ``log(depth in metres)`` is divided by this.
        min_valid: a resized pixel has depth when at least this fraction of the source
            pixels it covers have one.
    """

    width: int = 320
    height: int = 240
    depth_log_std: float = 0.8
    min_valid: float = 0.5

    def __post_init__(self) -> None:
        if self.width < 32 or self.height < 32 or self.width % 4 or self.height % 4:
            raise InputError(
                f"input size {self.width}x{self.height}: expected multiples of 4, at least 32"
            )
        if self.depth_log_std <= 0:
            raise InputError(f"input.depth_log_std={self.depth_log_std}: expected > 0")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> InputConfig:
        check_known_keys("input", d, cls)
        return cls(**d)


def check_frame(rgb, depth) -> tuple[np.ndarray, np.ndarray]:
    """Validate a frame: ``rgb (H, W, 3)`` uint8 and ``depth (H, W)`` float metres.

    The checks of :func:`cass.inference.inputs.check_frame` (ranks, dtypes, equal sizes),
    which also sets NaN, infinite and negative depth to 0 (missing) and refuses a depth map
    with no valid value; and the depth must be float (integer depth is likely millimetres).

    Returns:
        ``(H, W, 3)`` uint8 and ``(H, W)`` float32 metres, 0 = missing.

    Raises:
        InputError: naming ``rgb`` or ``depth`` and what was expected.
    """
    dtype = np.asarray(depth).dtype
    if np.issubdtype(dtype, np.number) and not np.issubdtype(dtype, np.floating):
        raise InputError(f"depth: expected float metres, got {dtype}")
    return check_rgbd(rgb, depth)


def input_size_for(height: int, width: int, cfg: InputConfig) -> tuple[int, int]:
    """``(h, w)`` network input size for an ``H x W`` frame: the training pixel count, the
    frame's aspect ratio, multiples of 4 (``(cfg.height, cfg.width)`` for the training size
    and any frame of its aspect ratio)."""
    s = np.sqrt(cfg.width * cfg.height / (width * height))
    h = max(32, int(round(height * s / 4)) * 4)
    w = max(32, int(round(width * s / 4)) * 4)
    return h, w


def resize_frame(
    rgb: np.ndarray, depth: np.ndarray, size: tuple[int, int], min_valid: float = 0.5
) -> tuple[np.ndarray, np.ndarray]:
    """Area-resize a frame.

    Args:
        rgb: ``(H, W, 3)`` uint8.
        depth: ``(H, W)`` float32 metres, 0 = missing.
        size: ``(h, w)`` output size.
        min_valid: fraction of valid source pixels below which an output pixel is missing.

    Returns:
        ``(h, w, 3)`` uint8 and ``(h, w)`` float32 metres: the mean of the valid depths
        under each output pixel, 0 where missing.
    """
    h, w = size
    if rgb.shape[:2] == (h, w):
        return rgb, depth
    small = cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA)
    valid = (depth > 0).astype(np.float32)
    cover = cv2.resize(valid, (w, h), interpolation=cv2.INTER_AREA)
    total = cv2.resize(depth, (w, h), interpolation=cv2.INTER_AREA)
    ok = cover >= min_valid
    d = np.where(ok, total / np.maximum(cover, 1e-6), 0.0).astype(np.float32)
    return small, d


def normalize_input(rgb: np.ndarray, depth: np.ndarray, cfg: InputConfig) -> np.ndarray:
    """``(h, w, 3)`` uint8 (or float in [0, 1]) and ``(h, w)`` metres -> ``(5, h, w)`` float32."""
    rgb = rgb.astype(np.float32) / 255.0 if rgb.dtype == np.uint8 else rgb.astype(np.float32)
    out = np.empty((5, *depth.shape), np.float32)
    out[:3] = ((rgb - RGB_MEAN) / RGB_STD).transpose(2, 0, 1)
    valid = depth > 0
    out[3] = np.where(valid, np.log(np.maximum(depth, 1e-3)) / cfg.depth_log_std, 0.0)
    out[4] = valid
    return out

"""Training-time augmentation of one instance sample: colour, depth noise, mask, crop jitter,
truncation.

Every transform draws from its own ``numpy.random.Generator`` (the item builder seeds one
per transform from ``(dataset seed, epoch seed, index)``), so a sample is a pure function of
its key, and switching one transform on or off changes nothing the others draw.

What each transform touches:

- colour jitter: the ``rgb`` crop only;
- depth noise: the ``points`` only (each point moves along its pixel's ray, so ``choose``
  still names the pixel it came from);
- mask erosion / dilation: which pixels are observed (``points`` and ``choose``), as a
  segmenter's mask that is a few pixels too tight or too loose;
- crop jitter: the crop box (``rgb``, ``choose``; pixels cut off by a smaller box leave the
  observed set, as with a detector's box);
- truncation: a synthetic image edge through the object, as if the camera's image ended
  there: the part beyond it leaves the observed set, the crop box is moved inside the
  smaller image and ``border`` is measured from its edges (``rgb``, ``choose``, ``points``,
  ``border``). Off by default.

None of them touches the ground truth (``R``, ``t``, ``size``, ``model_points``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from cass.errors import InputError, check_known_keys

__all__ = [
    "AugmentConfig",
    "jitter_color",
    "depth_noise",
    "morph_mask",
    "jitter_crop",
    "truncate_image",
]

_GREY = np.array([0.299, 0.587, 0.114], np.float32)
# RGB <-> YIQ: hue rotation is a rotation of the (I, Q) chroma plane
_RGB2YIQ = np.array(
    [
        [0.299, 0.587, 0.114],
        [0.59590059, -0.27455667, -0.32134392],
        [0.21153661, -0.52273617, 0.31119955],
    ]
)
_YIQ2RGB = np.linalg.inv(_RGB2YIQ)


@dataclass(frozen=True)
class AugmentConfig:
    """Switches and ranges of the training augmentation (all transforms but truncation on by
    default).

    Pass ``augment=False`` (the default of :class:`~cass.datasets.instances.InstanceDataset`)
    for validation and test data; :meth:`off` gives a config with every switch off, which
    yields exactly the un-augmented items.

    Attributes:
        color: colour jitter on the crop.
        brightness: intensities multiplied by ``U(1 - b, 1 + b)``.
        contrast: deviations from the crop's mean grey multiplied by ``U(1 - c, 1 + c)``.
        saturation: deviations from each pixel's grey multiplied by ``U(1 - s, 1 + s)``.
        hue: chroma rotated by ``U(-h, h)`` turns (YIQ hue rotation; 0.5 = half the wheel).
        depth_noise: Gaussian noise on the observed depths.
        depth_sigma: standard deviation at 0.4 m, metres.
        depth_sigma_quadratic: growth with distance: ``sigma(z) = depth_sigma +
            depth_sigma_quadratic * (z - 0.4)^2`` (metres; the Kinect axial-noise model of
            Nguyen et al. 2012 has 0.0012 and 0.0019).
        mask: erode or dilate the instance mask before the points are chosen.
        mask_probability: chance that the mask is changed at all.
        mask_pixels: the largest erosion / dilation radius in pixels (drawn uniformly from
            ``1..mask_pixels``, erosion and dilation equally likely).
        crop: jitter the crop box.
        crop_shift: the box centre moves by ``U(-a, a)`` times its side, in each axis.
        crop_scale: the side is multiplied by ``U(1 - s, 1 + s)``.
        truncate: cut the object with a synthetic image edge (:func:`truncate_image`), so
            that more samples look like objects cut by the image border.
        truncate_probability: chance that a cut is drawn for a sample (the item builder
            drops cuts it cannot make: see :mod:`cass.datasets.item`, step 0).
        truncate_max: the largest share of the object's tight box cut away, along the axis
            across the edge (drawn from ``U(0.05, truncate_max)``).
    """

    color: bool = True
    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.2
    hue: float = 0.02
    depth_noise: bool = True
    depth_sigma: float = 0.0012
    depth_sigma_quadratic: float = 0.0019
    mask: bool = True
    mask_probability: float = 0.5
    mask_pixels: int = 2
    crop: bool = True
    crop_shift: float = 0.05
    crop_scale: float = 0.1
    truncate: bool = False
    truncate_probability: float = 0.5
    truncate_max: float = 0.5

    def __post_init__(self) -> None:
        for name in ("brightness", "contrast", "saturation"):
            v = getattr(self, name)
            if not 0.0 <= v < 1.0:
                raise InputError(f"augment.{name}={v}: expected a value in [0, 1)")
        if not 0.0 <= self.hue <= 0.5:
            raise InputError(f"augment.hue={self.hue}: expected a value in [0, 0.5] (turns)")
        if self.depth_sigma < 0 or self.depth_sigma_quadratic < 0:
            raise InputError("augment.depth_sigma and depth_sigma_quadratic must be >= 0")
        if not 0.0 <= self.mask_probability <= 1.0:
            raise InputError(f"augment.mask_probability={self.mask_probability}: expected [0, 1]")
        if isinstance(self.mask_pixels, bool) or not isinstance(self.mask_pixels, int):
            raise InputError(f"augment.mask_pixels={self.mask_pixels!r}: expected an integer")
        if not 0 <= self.mask_pixels <= 16:
            raise InputError(f"augment.mask_pixels={self.mask_pixels}: expected 0..16")
        if not 0.0 <= self.crop_shift <= 0.25:
            raise InputError(f"augment.crop_shift={self.crop_shift}: expected [0, 0.25]")
        if not 0.0 <= self.crop_scale <= 0.5:
            raise InputError(f"augment.crop_scale={self.crop_scale}: expected [0, 0.5]")
        if not 0.0 <= self.truncate_probability <= 1.0:
            raise InputError(
                f"augment.truncate_probability={self.truncate_probability}: expected [0, 1]"
            )
        if not 0.05 <= self.truncate_max <= 0.9:
            raise InputError(f"augment.truncate_max={self.truncate_max}: expected [0.05, 0.9]")

    @classmethod
    def off(cls) -> AugmentConfig:
        """Every transform switched off (items equal the un-augmented ones)."""
        return cls(color=False, depth_noise=False, mask=False, crop=False, truncate=False)

    @property
    def active(self) -> bool:
        """Whether any transform is switched on."""
        return self.color or self.depth_noise or self.mask or self.crop or self.truncate

    def to_dict(self) -> dict:
        """Plain ``{field: value}`` (for configs and logs)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> AugmentConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise :class:`InputError` naming them."""
        check_known_keys("augment", d, cls)
        return cls(**d)


def jitter_color(rgb: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Brightness, contrast, saturation and hue jitter.

    Args:
        rgb: ``(S, S, 3)`` float32 RGB in [0, 1].
        cfg: the ranges.
        rng: the transform's generator.

    Returns:
        ``(S, S, 3)`` float32 in [0, 1].
    """
    b, c, s, h = rng.uniform(-1.0, 1.0, 4) * [cfg.brightness, cfg.contrast, cfg.saturation, cfg.hue]
    # saturation and hue are one linear map in YIQ: scale and rotate the chroma plane
    a = 2.0 * np.pi * h
    chroma = (1.0 + s) * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    yiq = np.eye(3)
    yiq[1:, 1:] = chroma
    M = (_YIQ2RGB @ yiq @ _RGB2YIQ).astype(np.float32) * np.float32(1.0 + b)
    out = rgb.reshape(-1, 3) @ M.T
    mean = float((out @ _GREY).mean()) if len(out) else 0.0
    out = (out - mean) * np.float32(1.0 + c) + np.float32(mean)
    return np.clip(out, 0.0, 1.0).reshape(rgb.shape).astype(np.float32)


def depth_noise(points: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Distance-scaled Gaussian noise on depth, each point moving along its pixel's ray.

    Args:
        points: ``(N, 3)`` float64 camera-frame points, ``z > 0``.
        cfg: the noise model.
        rng: the transform's generator.

    Returns:
        ``(N, 3)`` float64; ``z`` never drops below half its value.
    """
    z = points[:, 2]
    sigma = cfg.depth_sigma + cfg.depth_sigma_quadratic * (z - 0.4) ** 2
    z_new = np.maximum(z + rng.standard_normal(len(z)) * sigma, 0.5 * z)
    return points * (z_new / z)[:, None]


def morph_mask(mask: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Erode or dilate a mask by a few pixels (or leave it, see ``mask_probability``).

    Args:
        mask: ``(h, w)`` bool.
        cfg: the ranges.
        rng: the transform's generator.

    Returns:
        ``(h, w)`` bool (the input itself when unchanged).
    """
    if cfg.mask_pixels == 0:
        return mask
    u, grow, k = rng.random(), rng.random() < 0.5, int(rng.integers(1, cfg.mask_pixels + 1))
    if u >= cfg.mask_probability:
        return mask
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1))
    m = mask.astype(np.uint8)
    out = cv2.dilate(m, kernel) if grow else cv2.erode(m, kernel)
    return out.astype(bool)


def jitter_crop(cfg: AugmentConfig, rng: np.random.Generator) -> tuple[float, tuple[float, float]]:
    """Draw a crop jitter.

    Returns:
        ``scale`` and ``(dy, dx)`` for :func:`cass.datasets.crops.square_box`.
    """
    scale = 1.0 + rng.uniform(-cfg.crop_scale, cfg.crop_scale)
    dy, dx = rng.uniform(-cfg.crop_shift, cfg.crop_shift, 2)
    return float(scale), (float(dy), float(dx))


def truncate_image(
    tight: np.ndarray, image_size: tuple[int, int], cfg: AugmentConfig, rng: np.random.Generator
) -> np.ndarray | None:
    """Draw a synthetic image edge through an object (or none: see ``truncate_probability``).

    One of the image's four edges (top, left, bottom, right, equally likely) is moved onto
    the object's tight box so that a share ``U(0.05, truncate_max)`` of the box's height
    (top, bottom) or width (left, right) lies beyond it, at least one pixel row or column.

    Args:
        tight: ``(4,)`` the object's tight mask box ``(y1, x1, y2, x2)`` in frame pixels.
        image_size: ``(H, W)``.
        cfg: the ranges.
        rng: the transform's generator.

    Returns:
        ``(4,)`` int64 the smaller image ``(y1, x1, y2, x2)`` in frame pixels (exclusive
        ends), or ``None`` when no cut is drawn or the box is too thin to lose a row or
        column and keep one.
    """
    u, edge, share = rng.random(), int(rng.integers(4)), rng.uniform(0.05, cfg.truncate_max)
    if u >= cfg.truncate_probability:
        return None
    y1, x1, y2, x2 = (int(v) for v in tight)
    image = np.array([0, 0, image_size[0], image_size[1]], np.int64)
    extent = y2 - y1 if edge in (0, 2) else x2 - x1
    cut = max(1, int(round(share * extent)))
    if cut >= extent:
        return None
    if edge == 0:
        image[0] = y1 + cut
    elif edge == 1:
        image[1] = x1 + cut
    elif edge == 2:
        image[2] = y2 - cut
    else:
        image[3] = x2 - cut
    return image

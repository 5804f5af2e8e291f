"""Encodings of the NOCS per-frame files, as pure array <-> bytes functions.

PNG channel order follows OpenCV (BGR), as every NOCS-family reader uses ``cv2.imread``.

- ``_color.png``: 8-bit colour.
- ``_depth.png``: uint16 millimetres (Real style), or CAMERA's 3-channel form where
  depth = channel1 * 256 + channel2 (OpenCV order) and 32001 marks "no depth".
- ``_mask.png``: instance id per pixel (readers take channel 2), 255 = background
  (some Real test frames use 0).
- ``_coord.png``: NOCS map; OpenCV channels reversed give (x, y, z) / 255, with
  ``z = 1 - z``, minus 0.5.
- ``_meta.txt``: ``inst_id cls_id synset model_id`` (CAMERA) or ``inst_id cls_id model``
  (Real) per line.
"""

from __future__ import annotations

import cv2
import numpy as np

from cass.errors import InputError

__all__ = [
    "encode_png",
    "decode_png",
    "depth_to_png16",
    "depth_from_png",
    "mask_to_png",
    "mask_from_png",
    "coord_to_png",
    "coord_from_png",
    "MetaLine",
    "format_meta",
    "parse_meta",
    "CAMERA_NO_DEPTH",
    "MASK_BACKGROUND",
]

CAMERA_NO_DEPTH = 32001
# CAMERA's 3-channel depth holds object depths of a few metres (and CAMERA_NO_DEPTH): an
# 8-bit colour image read that way puts most pixels beyond this
CAMERA_DEPTH_MAX_MM = 20000
CAMERA_FAR_SHARE = 0.01  # the share of such pixels that marks an image as not a depth
MASK_BACKGROUND = 255
# The "sub" row filter, zlib level 1 and the RLE strategy: on our sensor-noisy frames this
# encodes ~3x faster than OpenCV's defaults for files within 10% of their size (measured:
# colour 8.7 ms / 441 KB against 30 ms / 486 KB); deflate finds few long matches in noise.
PNG_PARAMS = [
    cv2.IMWRITE_PNG_COMPRESSION,
    1,
    cv2.IMWRITE_PNG_STRATEGY,
    cv2.IMWRITE_PNG_STRATEGY_RLE,
    cv2.IMWRITE_PNG_FILTER,
    cv2.IMWRITE_PNG_FILTER_SUB,
]
# (x, y, z, 1) -> OpenCV's (B, G, R) = 255 * (0.5 - z, y + 0.5, x + 0.5)
_COORD_TO_BGR = np.array([[0, 0, -255, 127.5], [0, 255, 0, 127.5], [255, 0, 0, 127.5]], np.float32)


def encode_png(image: np.ndarray) -> bytes:
    """Encode ``(H, W)`` or ``(H, W, 3)`` uint8/uint16 (OpenCV channel order) as PNG."""
    ok, buf = cv2.imencode(".png", image, PNG_PARAMS)
    if not ok:
        raise ValueError(f"PNG encoding failed for an array of {image.shape} {image.dtype}")
    return buf.tobytes()


def decode_png(path, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    """Read an image file; a missing, truncated or corrupt file raises :class:`InputError`."""
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    img = cv2.imdecode(data, flags) if data.size else None
    if img is None:
        raise InputError(f"{path}: not a readable image (empty, truncated or corrupt)")
    if (
        data.size >= 12
        and data[:8].tobytes() == b"\x89PNG\r\n\x1a\n"
        and (data[-8:-4].tobytes() != b"IEND")
    ):
        raise InputError(f"{path}: truncated PNG (no IEND chunk at the end)")
    return img


def depth_to_png16(depth_m: np.ndarray) -> np.ndarray:
    """``(H, W)`` metres -> uint16 millimetres (rounded; 0 stays 0, clipped at 65.535 m)."""
    mm = np.rint(np.nan_to_num(depth_m, nan=0.0) * 1000.0)
    return np.clip(mm, 0, 65535).astype(np.uint16)


def depth_from_png(img: np.ndarray, path="depth") -> np.ndarray:
    """Decode a NOCS depth image to ``(H, W)`` float32 metres (0 = none).

    Accepts uint16 single-channel millimetres (Real, composed CAMERA depth, ours) and
    CAMERA's 8-bit 3-channel encoding. A 3-channel image whose pixels mostly decode beyond
    :data:`CAMERA_DEPTH_MAX_MM` (a colour image given as depth) is refused.
    """
    if img.ndim == 3:
        if img.shape[2] != 3:
            raise InputError(
                f"{path}: depth image has {img.shape[2]} channels; expected 1 (uint16 "
                "millimetres) or 3 (CAMERA's 8-bit encoding)"
            )
        if img.dtype != np.uint8:
            raise InputError(
                f"{path}: a 3-channel {img.dtype} image; expected one channel of uint16 "
                "millimetres, or CAMERA's 8-bit 3-channel depth"
            )
        mm = img[:, :, 1].astype(np.uint32) * 256 + img[:, :, 2].astype(np.uint32)
        far = float(np.mean((mm > CAMERA_DEPTH_MAX_MM) & (mm != CAMERA_NO_DEPTH)))
        if far > CAMERA_FAR_SHARE:
            raise InputError(
                f"{path}: an 8-bit 3-channel image that does not read as CAMERA's depth "
                f"(channel 1 x 256 + channel 2, OpenCV order): {far:.0%} of its pixels would "
                f"lie beyond {CAMERA_DEPTH_MAX_MM / 1000:g} m (a colour image?); expected one "
                "channel of uint16 millimetres, or CAMERA's 3-channel depth"
            )
        mm[mm == CAMERA_NO_DEPTH] = 0
    elif img.ndim == 2:
        if img.dtype != np.uint16:
            raise InputError(f"{path}: depth image is {img.dtype}; expected uint16 millimetres")
        mm = img
    else:
        raise InputError(f"{path}: depth image of shape {img.shape}; expected (H, W) or (H, W, 3)")
    return (mm.astype(np.float32) / 1000.0).astype(np.float32)


def mask_to_png(mask: np.ndarray) -> np.ndarray:
    """``(H, W)`` int instance ids (0 = background) -> uint8 with 255 = background."""
    if mask.max(initial=0) >= MASK_BACKGROUND or mask.min(initial=0) < 0:
        raise ValueError("instance ids must lie in 1..254")
    return np.where(mask > 0, mask, MASK_BACKGROUND).astype(np.uint8)


def mask_from_png(img: np.ndarray, background: int = MASK_BACKGROUND) -> np.ndarray:
    """NOCS mask image -> ``(H, W)`` int32 instance ids with 0 = background.

    Channel 2 of a colour image (as NOCS reads it) or the single channel of a grey one.
    """
    ids = (img[:, :, 2] if img.ndim == 3 else img).astype(np.int32)
    ids[ids == background] = 0
    return ids


def coord_to_png(coord: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` NOCS coords in [-0.5, 0.5] -> uint8 BGR image (0 off the objects).

    Values are rounded to the nearest of the 256 levels (OpenCV kernels: ~15x numpy's speed).
    """
    bgr = cv2.transform(np.ascontiguousarray(coord, dtype=np.float32), _COORD_TO_BGR)
    np.maximum(bgr, 0, out=bgr)
    img = cv2.convertScaleAbs(bgr)  # rounds, saturates at 255
    return cv2.bitwise_and(img, img, mask=valid.astype(np.uint8))


def coord_from_png(img: np.ndarray, path="coord") -> np.ndarray:
    """uint8 BGR NOCS image -> ``(H, W, 3)`` float32 coords (x, y, z) in [-0.5, 0.5]."""
    if img.ndim != 3 or img.shape[2] < 3:
        raise InputError(f"{path}: NOCS map of shape {img.shape}; expected (H, W, 3)")
    c = img[:, :, 2::-1].astype(np.float32) / 255.0
    c[..., 2] = 1.0 - c[..., 2]
    return c - 0.5


class MetaLine(tuple):
    """One ``_meta.txt`` line: ``(inst_id, cls_id, synset, model_id)``; synset '' for Real."""

    __slots__ = ()

    def __new__(cls, inst_id: int, cls_id: int, synset: str, model_id: str):
        return super().__new__(cls, (int(inst_id), int(cls_id), synset, model_id))

    inst_id = property(lambda self: self[0])
    cls_id = property(lambda self: self[1])
    synset = property(lambda self: self[2])
    model_id = property(lambda self: self[3])


def format_meta(lines: list[MetaLine]) -> str:
    """CAMERA-style (4 columns) meta text, or Real style when every synset is empty."""
    out = []
    for m in lines:
        out.append(
            f"{m.inst_id} {m.cls_id} {m.synset} {m.model_id}"
            if m.synset
            else f"{m.inst_id} {m.cls_id} {m.model_id}"
        )
    return "\n".join(out) + ("\n" if out else "")


def parse_meta(text: str, path="meta") -> list[MetaLine]:
    """Parse either meta format; a malformed line raises :class:`InputError` with its number."""
    lines = []
    for no, raw in enumerate(text.splitlines(), 1):
        words = raw.split()
        if not words:
            continue
        try:
            if len(words) == 4:
                lines.append(MetaLine(int(words[0]), int(words[1]), words[2], words[3]))
            elif len(words) == 3:
                lines.append(MetaLine(int(words[0]), int(words[1]), "", words[2]))
            else:
                raise ValueError
        except ValueError:
            raise InputError(
                f"{path}, line {no}: {raw.strip()!r} does not parse; expected "
                "'inst_id cls_id synset model_id' (CAMERA) or 'inst_id cls_id model' (Real)"
            ) from None
    return lines

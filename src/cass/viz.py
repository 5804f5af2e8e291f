"""Pictures for people: depth and mask colouring, projected 3D boxes and axes, frame panels."""

from __future__ import annotations

import cv2
import numpy as np

from cass.categories import by_id
from cass.geometry.boxes import box_corners
from cass.geometry.projection import project
from cass.geometry.transforms import transform_points

__all__ = [
    "colorize_depth",
    "colorize_mask",
    "nocs_to_rgb",
    "draw_pose",
    "frame_panel",
    "CLASS_COLORS",
]

# edges of the box in the corner order of cass.geometry.boxes: top face, bottom face, verticals
BOX_EDGES = (
    (0, 1),
    (1, 3),
    (3, 2),
    (2, 0),
    (4, 5),
    (5, 7),
    (7, 6),
    (6, 4),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
)

# RGB per class id (0 = distractor / unknown)
CLASS_COLORS = {
    0: (160, 160, 160),
    1: (230, 25, 75),
    2: (60, 180, 75),
    3: (255, 225, 25),
    4: (0, 130, 200),
    5: (245, 130, 48),
    6: (145, 30, 180),
}


def colorize_depth(depth: np.ndarray, lo: float | None = None, hi: float | None = None):
    """``(H, W)`` metres -> ``(H, W, 3)`` uint8 RGB (turbo colormap; missing depth black)."""
    valid = depth > 0
    if not valid.any():
        return np.zeros((*depth.shape, 3), np.uint8)
    lo = float(np.percentile(depth[valid], 1)) if lo is None else lo
    hi = float(np.percentile(depth[valid], 99)) if hi is None else hi
    norm = np.clip((depth - lo) / max(hi - lo, 1e-6), 0, 1)
    img = cv2.applyColorMap((norm * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1]
    img = img.copy()
    img[~valid] = 0
    return img


def colorize_mask(mask: np.ndarray) -> np.ndarray:
    """``(H, W)`` instance ids (0 = background) -> ``(H, W, 3)`` uint8 RGB, one hue per id."""
    ids = mask.astype(np.int64)
    hue = (ids * 47) % 180
    hsv = np.stack([hue, np.full_like(hue, 200), np.full_like(hue, 230)], -1).astype(np.uint8)
    img = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    img[ids == 0] = 0
    return img


def nocs_to_rgb(coord: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """``(H, W, 3)`` NOCS coordinates -> the usual RGB picture of the NOCS map."""
    img = np.clip((coord + 0.5) * 255, 0, 255).astype(np.uint8)
    if valid is not None:
        img[~valid] = 0
    return img


def draw_pose(
    image: np.ndarray,
    K: np.ndarray,
    RT: np.ndarray,
    scales: np.ndarray,
    color=(0, 255, 0),
    label: str | None = None,
    thickness: int = 2,
) -> np.ndarray:
    """Draw a posed 3D box and the object's axes (x red, y green, z blue) in place.

    Args:
        image: ``(H, W, 3)`` uint8 RGB, modified and returned.
        K: ``(3, 3)`` intrinsics.
        RT: ``(4, 4)`` sRT camera <- object (NOCS convention; any scale).
        scales: ``(3,)`` box extents in the object units of ``RT``.
    """
    corners = transform_points(RT, box_corners(scales))
    if (corners[:, 2] <= 1e-3).any():
        return image  # behind the camera
    uv = np.rint(project(corners, K)).astype(np.int32)
    for a, b in BOX_EDGES:
        cv2.line(image, tuple(uv[a]), tuple(uv[b]), color, thickness, cv2.LINE_AA)
    axes = np.vstack([np.zeros(3), np.diag(np.asarray(scales, float) * 0.6)])
    auv = np.rint(project(transform_points(RT, axes), K)).astype(np.int32)
    for k, c in enumerate(((255, 0, 0), (0, 255, 0), (0, 0, 255))):
        cv2.arrowedLine(
            image, tuple(auv[0]), tuple(auv[k + 1]), c, thickness, cv2.LINE_AA, tipLength=0.15
        )
    if label:
        top = uv[np.argmin(uv[:, 1])]
        org = (int(top[0]) - 20, max(int(top[1]) - 6, 12))
        cv2.putText(image, label, org, cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(image, label, org, cv2.FONT_HERSHEY_SIMPLEX, 0.45, color, 1, cv2.LINE_AA)
    return image


def _titled(img: np.ndarray, title: str) -> np.ndarray:
    out = np.ascontiguousarray(img.copy())
    cv2.rectangle(out, (0, 0), (len(title) * 9 + 10, 22), (0, 0, 0), -1)
    cv2.putText(out, title, (5, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def frame_panel(record) -> np.ndarray:
    """A 2x3 picture of a :class:`~cass.datasets.record.FrameRecord` for a person to check:
    colour, depth, instance masks / NOCS map, ground-truth boxes and axes, the object list.

    Returns:
        ``(2H, 3W, 3)`` uint8 RGB.
    """
    h, w = record.depth.shape
    K = record.intrinsics.K
    overlay = record.color.copy()
    lines = [f"{record.name}", f"{len(record.class_ids)} annotated objects", ""]
    sizes = record.sizes
    for i, cid in enumerate(record.class_ids):
        name = by_id(cid).name
        draw_pose(overlay, K, record.RTs[i], record.scales[i], CLASS_COLORS[int(cid)], name)
        d = np.linalg.norm(record.RTs[i][:3, 3])
        hv = (
            ""
            if name != "mug"
            else ("  handle seen" if record.handle_visibility[i] else "  handle hidden")
        )
        lines.append(
            f"id {record.instance_ids[i]:>3} {name:<7} "
            f"{' x '.join(f'{100 * v:.1f}' for v in sizes[i])} cm  at {d:.2f} m{hv}"
        )
    valid = np.isin(record.mask, record.instance_ids)
    depth_cov = (record.depth > 0).mean() * 100
    lines += ["", f"depth coverage {depth_cov:.1f}% of pixels"]
    text = np.zeros((h, w, 3), np.uint8)
    for k, line in enumerate(lines[: h // 18]):
        cv2.putText(
            text,
            line,
            (8, 20 + 18 * k),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (230, 230, 230),
            1,
            cv2.LINE_AA,
        )
    top = np.hstack(
        [
            _titled(record.color, "colour"),
            _titled(colorize_depth(record.depth), "depth"),
            _titled(colorize_mask(record.mask), "instance mask"),
        ]
    )
    bottom = np.hstack(
        [
            _titled(nocs_to_rgb(record.coord, valid), "NOCS map"),
            _titled(overlay, "ground truth: 3D boxes, axes"),
            text,
        ]
    )
    return np.vstack([top, bottom])


def write_rgb_png(path, rgb: np.ndarray) -> None:
    """Write an ``(H, W, 3)`` uint8 RGB image as a PNG, atomically."""
    from cass.atomic import atomic_write_bytes
    from cass.datasets.encoding import encode_png

    atomic_write_bytes(path, encode_png(np.ascontiguousarray(rgb[..., ::-1])))

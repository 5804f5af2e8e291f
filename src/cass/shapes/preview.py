"""Quick look at shapes: a numpy point-splat renderer and a matplotlib contact sheet.

This is for people checking the variety of generated or imported shapes, not the scene
renderer (see :mod:`cass.render`): dense surface samples are shaded with a headlight and
splatted with a z-buffer, orthographic, from above the front-right (+x, +y, +z) quadrant so
mug handles (+x), camera lenses and laptop screens (+z) face the viewer.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from cass.shapes.mesh import Shape
from cass.shapes.sampling import sample_surface

__all__ = ["view_basis", "render_preview", "contact_sheet"]


def view_basis(elev_deg: float, azim_deg: float) -> np.ndarray:
    """Rows ``(right, up, towards_viewer)`` ``(3, 3)`` of an orthographic view.

    ``azim_deg`` turns the viewer about +y from +z towards +x; ``elev_deg`` raises it.
    """
    el, az = np.radians(elev_deg), np.radians(azim_deg)
    d = np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])
    right = np.cross([0.0, 1.0, 0.0], d)
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(d, right), d])


def render_preview(
    shape: Shape,
    size: int = 256,
    elev: float = 25.0,
    azim: float = 40.0,
    points: int | None = None,
    extent: float | None = None,
    seed: int = 0,
) -> np.ndarray:
    """Render a shape to an RGB image by splatting shaded surface samples.

    Args:
        shape: the shape (canonical frame).
        size: image width and height in pixels.
        elev, azim: view direction in degrees (see :func:`view_basis`).
        points: number of surface samples (default ``2 * size**2``).
        extent: metres spanned by the image width; by default fitted to the shape.
        seed: sampling seed.

    Returns:
        ``(size, size, 3)`` uint8 image on a white background.
    """
    basis = view_basis(elev, azim)
    points = int(points or 2 * size * size)
    s = sample_surface(
        shape.vertices, shape.faces, points, seed, name=shape.key, skip=shape.interior
    )
    tri = shape.vertices.astype(np.float64)[shape.faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-20)
    n = fn[s.face_index]
    facing = n @ basis[2]
    keep = facing > -0.05
    cam = s.points[keep] @ basis.T
    n = n[keep]
    col = s.interpolate(shape.colors, shape.faces)[keep]
    spec = s.interpolate(shape.specular[:, None], shape.faces)[keep, 0]
    light = basis.T @ np.array([-0.35, 0.55, 1.0])
    light /= np.linalg.norm(light)
    lam = np.clip(n @ light, 0.0, 1.0)
    half = light + basis[2]
    half /= np.linalg.norm(half)
    hl = np.clip(n @ half, 0.0, 1.0) ** 40 * spec * 0.6
    rgb = np.clip(col * (0.3 + 0.7 * lam)[:, None] + hl[:, None], 0.0, 1.0)
    if extent is None:
        r = np.abs(shape.vertices.astype(np.float64) @ basis[:2].T).max()
        extent = 2.2 * max(float(r), 1e-6)
    px = size / extent
    u = np.floor(cam[:, 0] * px + size / 2).astype(np.int64)
    v = np.floor(size / 2 - cam[:, 1] * px).astype(np.int64)
    offs = np.array([[0, 0], [1, 0], [0, 1], [1, 1], [-1, 0], [0, -1]])
    uu = (u[:, None] + offs[None, :, 0]).ravel()
    vv = (v[:, None] + offs[None, :, 1]).ravel()
    depth = np.repeat(cam[:, 2], len(offs))
    color = np.repeat(rgb, len(offs), axis=0)
    ok = (uu >= 0) & (uu < size) & (vv >= 0) & (vv < size)
    pix = vv[ok] * size + uu[ok]
    depth, color = depth[ok], color[ok]
    order = np.lexsort((-depth, pix))
    pix, color = pix[order], color[order]
    first = np.concatenate([[True], pix[1:] != pix[:-1]])
    img = np.ones((size * size, 3))
    img[pix[first]] = color[first]
    return np.round(img.reshape(size, size, 3) * 255).astype(np.uint8)


def contact_sheet(
    shapes: Sequence[Shape],
    path: str | os.PathLike,
    cols: int = 6,
    size: int = 256,
    titles: Sequence[str] | None = None,
    views: Sequence[tuple[float, float]] = ((25.0, 40.0),),
) -> None:
    """Save a PNG grid of previews with each shape's key and size (cm), atomically.

    Args:
        shapes: the shapes to show.
        path: destination ``.png``.
        cols: shapes per row.
        size: pixels per preview.
        titles: one caption per shape; defaults to ``"<key>\\n<sx x sy x sz> cm"``.
        views: ``(elev, azim)`` pairs; each shape gets one tile per view, side by side.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from cass.atomic import atomic_write

    if not shapes:
        raise ValueError("contact_sheet needs at least one shape")
    nv = len(views)
    tiles = len(shapes) * nv
    cols = max(1, min(cols * nv, tiles))
    rows = -(-tiles // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(cols * 2.0, rows * 2.25), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for i, shape in enumerate(shapes):
        if titles is not None:
            title = titles[i]
        else:
            sx, sy, sz = shape.size * 100
            title = f"{shape.key}\n{sx:.1f} x {sy:.1f} x {sz:.1f} cm, {len(shape.faces)} tris"
        for j, (el, az) in enumerate(views):
            ax = axes.ravel()[i * nv + j]
            ax.imshow(render_preview(shape, size=size, elev=el, azim=az))
            ax.set_title(title if j == 0 else f"(view {el:.0f}/{az:.0f})", fontsize=6)
    fig.tight_layout(pad=0.3)
    try:
        atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=100))
    finally:
        plt.close(fig)

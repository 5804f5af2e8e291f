"""Losses of the CASS network (torch): Chamfer distance, KL divergence, the pose loss.

Pure functions on tensors; device and dtype follow the inputs. Units: point clouds in metres,
so the Chamfer distance is in square metres and the pose loss in metres. Rotation
matrices act on column vectors (``x_cam = R @ x_obj + t``); quaternions are scalar first
``(w, x, y, z)``, as in :mod:`cass.geometry.rotations` (``roma`` uses ``(x, y, z, w)``).

Under ``torch.autocast`` the losses compute in float32 (half-precision inputs are upcast):
squared distances of metric points lose millimetres in float16.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from cass.errors import InputError
from cass.geometry.rotations import rotation_about_y

__all__ = [
    "box_extent_loss",
    "chamfer_distance",
    "kl_divergence",
    "nocs_map_loss",
    "nocs_targets",
    "pose_loss",
    "quaternion_to_matrix",
    "rotation_6d_to_matrix",
    "rotation_loss",
    "squared_distances",
]


def _check_cloud(t: Tensor, name: str) -> None:
    if not isinstance(t, Tensor):
        raise InputError(f"{name}: expected a torch.Tensor, got {type(t).__name__}")
    if t.ndim != 3 or t.shape[-1] != 3:
        raise InputError(f"{name}: expected shape (B, N, 3), got {tuple(t.shape)}")


def _check_cloud_pair(x: Tensor, y: Tensor, name: str) -> None:
    _check_cloud(x, f"{name} x")
    _check_cloud(y, f"{name} y")
    if x.shape[0] != y.shape[0] or x.shape[1] == 0 or y.shape[1] == 0:
        raise InputError(
            f"{name}: expected (B, N, 3) and (B, M, 3) with the same B and N, M > 0, "
            f"got {tuple(x.shape)} and {tuple(y.shape)}"
        )


def _full_precision(*tensors: Tensor) -> tuple[Tensor, ...]:
    # half-precision inputs (autocast) are upcast: squared metric distances need float32
    low = (torch.float16, torch.bfloat16)
    return tuple(t.float() if t.dtype in low else t for t in tensors)


def _no_autocast(t: Tensor) -> torch.autocast:
    return torch.autocast(device_type=t.device.type, enabled=False)


def squared_distances(x: Tensor, y: Tensor) -> Tensor:
    """All squared distances between two batches of clouds, ``|x|^2 + |y|^2 - 2 x y^T``.

    The matrix-product form (one batched GEMM) is about twice as fast as ``torch.cdist`` on
    CPU. Rounding can make it slightly negative, so it is clamped at 0; its gradient is the
    exact ``2 (x - y)`` away from the clamp.

    Args:
        x: ``(B, N, 3)`` points.
        y: ``(B, M, 3)`` points.

    Returns:
        ``(B, N, M)`` squared distances.
    """
    xx = (x * x).sum(-1)
    yy = (y * y).sum(-1)
    d2 = torch.baddbmm(xx.unsqueeze(2) + yy.unsqueeze(1), x, y.transpose(1, 2), alpha=-2.0)
    return d2.clamp_min(0.0)


def chamfer_distance(x: Tensor, y: Tensor) -> Tensor:
    """Symmetric Chamfer distance: mean squared nearest distance x->y plus y->x.

    Args:
        x: ``(B, N, 3)`` point clouds.
        y: ``(B, M, 3)`` point clouds (``M`` may differ from ``N``).

    Returns:
        ``(B,)`` ``mean_i min_j |x_i - y_j|^2 + mean_j min_i |x_i - y_j|^2`` (square units of
        the input, so m^2 for metric clouds). Zero for identical clouds.

    Raises:
        InputError: on shapes other than ``(B, N, 3)`` / ``(B, M, 3)`` with equal ``B``.
    """
    _check_cloud_pair(x, y, "chamfer_distance")
    with _no_autocast(x):
        x, y = _full_precision(x, y)
        d2 = squared_distances(x, y)
    return d2.min(dim=2).values.mean(dim=1) + d2.min(dim=1).values.mean(dim=1)


def box_extent_loss(x: Tensor, y: Tensor) -> Tensor:
    """Squared distance between the axis-aligned boxes of two clouds, summed over the 6 faces.

    The size CASS reports is the box of the reconstruction, which a few stray points can
    inflate at almost no Chamfer cost (4 of 500 points 2.5 cm out add ~5e-6 m^2). This term
    puts the box itself in the loss; its gradient reaches only each axis's extreme points.

    Args:
        x: ``(B, N, 3)`` reconstructed clouds.
        y: ``(B, M, 3)`` target clouds.

    Returns:
        ``(B,)`` ``sum_axes (max x - max y)^2 + (min x - min y)^2`` (m^2 for metric clouds).
    """
    _check_cloud_pair(x, y, "box_extent_loss")
    with _no_autocast(x):
        x, y = _full_precision(x, y)
        hi = (x.amax(dim=1) - y.amax(dim=1)).square()
        lo = (x.amin(dim=1) - y.amin(dim=1)).square()
    return (hi + lo).sum(dim=1)


def kl_divergence(mu: Tensor, logvar: Tensor) -> Tensor:
    """KL(N(mu, exp(logvar)) || N(0, I)), summed over channels, averaged over the batch.

    Args:
        mu: ``(B, N)`` posterior means.
        logvar: ``(B, N)`` posterior log-variances (natural log).

    Returns:
        Scalar ``mean_b 0.5 * sum_k (mu^2 + exp(logvar) - 1 - logvar)``, in nats.
    """
    if mu.ndim != 2 or mu.shape != logvar.shape:
        raise InputError(
            f"kl_divergence: expected mu and logvar of the same shape (B, N), got "
            f"{tuple(mu.shape)} and {tuple(logvar.shape)}"
        )
    with _no_autocast(mu):
        mu, logvar = _full_precision(mu, logvar)
        per_sample = 0.5 * (mu.square() + logvar.exp() - 1.0 - logvar).sum(dim=1)
    return per_sample.mean()


def _safe_norm(v: Tensor, dim: int = -1) -> Tensor:
    # sqrt clamped away from 0 so that a zero vector has a zero (not NaN) gradient.
    return (v * v).sum(dim).clamp_min(1e-24).sqrt()


def pose_loss(
    points: Tensor,
    R_pred: Tensor,
    t_pred: Tensor,
    R_gt: Tensor,
    t_gt: Tensor,
    symmetric: Tensor,
) -> Tensor:
    """The CASS / DenseFusion pose loss (ADD, and ADD-S for symmetric rows), per instance.

    For each instance with canonical points ``x_i`` (its ground-truth model cloud, metric):
    non-symmetric rows give ``mean_i |(R x_i + t) - (R* x_i + t*)|``; symmetric rows relax
    the correspondence to the nearest neighbour, ``mean_i min_j |(R x_i + t) - (R* x_j +
    t*)|`` (DenseFusion's ADD-S), which is invariant to any rotation that maps the cloud
    onto itself. Nearest neighbours are found with the matrix-product form and the distance
    is then computed exactly from the chosen pair, so values and gradients are exact.

    Args:
        points: ``(B, M, 3)`` canonical object points, metres.
        R_pred: ``(B, 3, 3)`` predicted rotations (object to camera).
        t_pred: ``(B, 3)`` predicted translations, metres.
        R_gt: ``(B, 3, 3)`` ground-truth rotations.
        t_gt: ``(B, 3)`` ground-truth translations.
        symmetric: ``(B,)`` bool, rows compared up to symmetry.

    Returns:
        ``(B,)`` mean point distance per instance, metres.
    """
    _check_cloud(points, "pose_loss points")
    B = points.shape[0]
    for name, t, tail in (
        ("R_pred", R_pred, (3, 3)),
        ("t_pred", t_pred, (3,)),
        ("R_gt", R_gt, (3, 3)),
        ("t_gt", t_gt, (3,)),
    ):
        if tuple(t.shape) != (B, *tail):
            raise InputError(f"pose_loss {name}: expected shape {(B, *tail)}, got {tuple(t.shape)}")
    if tuple(symmetric.shape) != (B,):
        raise InputError(
            f"pose_loss symmetric: expected shape ({B},), got {tuple(symmetric.shape)}"
        )
    with _no_autocast(points):
        points, R_pred, t_pred, R_gt, t_gt = _full_precision(points, R_pred, t_pred, R_gt, t_gt)
        pred = points @ R_pred.transpose(1, 2) + t_pred.unsqueeze(1)  # (B, M, 3)
        gt = points @ R_gt.transpose(1, 2) + t_gt.unsqueeze(1)
    add = _safe_norm(pred - gt).mean(dim=1)
    sym = symmetric.to(torch.bool)
    if not bool(sym.any()):
        return add
    with torch.no_grad(), _no_autocast(pred):
        nn_idx = squared_distances(pred, gt).argmin(dim=2)  # (B, M)
    nearest = torch.gather(gt, 1, nn_idx.unsqueeze(-1).expand(-1, -1, 3))
    adds = _safe_norm(pred - nearest).mean(dim=1)
    return torch.where(sym, adds, add)


def nocs_targets(points: Tensor, R: Tensor, t: Tensor, size: Tensor) -> Tensor:
    """The NOCS coordinates of observed points under their ground-truth pose.

    ``x = R^T (p - t) / |size|``: the point in the object frame (centred on its tight
    box), divided by the box diagonal, so the object spans ``[-0.5, 0.5]`` at most (NOCS
    adds 0.5; NOCS.md).

    Args:
        points: ``(B, P, 3)`` observed points, camera frame, metres.
        R: ``(B, 3, 3)`` object-to-camera rotations; t: ``(B, 3)`` translations, metres.
        size: ``(B, 3)`` tight box extents, metres.

    Returns:
        ``(B, P, 3)`` NOCS coordinates.
    """
    _check_cloud(points, "nocs_targets points")
    diag = size.norm(dim=1).clamp_min(1e-9)
    local = (points - t.unsqueeze(1)) @ R  # R^T (p - t), row vectors
    return local / diag[:, None, None]


def nocs_map_loss(pred: Tensor, target: Tensor, symmetric: Tensor, steps: int = 6) -> Tensor:
    """NOCS's coordinate loss, per instance: soft L1 (smooth L1, threshold 0.1), mean over
    points and axes; for symmetric rows the least over ``steps`` turns of the target about
    the y axis by ``2 pi k / steps`` (NOCS uses 6 for its symmetric categories).

    Args:
        pred: ``(B, P, 3)`` predicted NOCS coordinates.
        target: ``(B, P, 3)`` their targets (:func:`nocs_targets`).
        symmetric: ``(B,)`` bool.
        steps: turns tried for symmetric rows (>= 1).

    Returns:
        ``(B,)`` losses.
    """
    _check_cloud_pair(pred, target, "nocs_map_loss")
    if pred.shape != target.shape:
        raise InputError(
            f"nocs_map_loss: expected pred and target of one shape, got {tuple(pred.shape)} "
            f"and {tuple(target.shape)}"
        )
    if steps < 1:
        raise InputError(f"nocs_map_loss steps: expected >= 1, got {steps}")
    sym = symmetric.to(torch.bool)
    with _no_autocast(pred):
        pred, target = _full_precision(pred, target)
        loss = torch.nn.functional.smooth_l1_loss(pred, target, beta=0.1, reduction="none")
        loss = loss.mean(dim=(1, 2))  # (B,)
        if steps > 1 and bool(sym.any()):  # only symmetric rows are turned
            turns = rotation_about_y(2 * np.pi * np.arange(steps) / steps)
            Ry = torch.as_tensor(turns, dtype=pred.dtype, device=pred.device)  # (K, 3, 3)
            turned = torch.einsum("kij,bpj->bkpi", Ry, target[sym])  # (S, K, P, 3)
            per = torch.nn.functional.smooth_l1_loss(
                pred[sym].unsqueeze(1).expand_as(turned), turned, beta=0.1, reduction="none"
            ).mean(dim=(2, 3))  # (S, K); turn 0 is the identity
            loss = loss.clone()
            loss[sym] = per.min(dim=1).values
    return loss


def rotation_loss(R_pred: Tensor, R_gt: Tensor, symmetric: Tensor) -> Tensor:
    """Direct rotation error: ``|R - R*|_F^2``, or ``|R e_y - R* e_y|^2`` for symmetric rows.

    ``|R - R*|_F^2 = 4 (1 - cos theta)`` for a rotation error ``theta`` (8 at 180 degrees)
    and has no minimum other than ``R = R*``; for symmetric rows only the symmetry axis
    (canonical y) is compared, ``2 (1 - cos)`` of the angle between the axes.

    Args:
        R_pred: ``(B, 3, 3)`` predicted rotations.
        R_gt: ``(B, 3, 3)`` ground-truth rotations.
        symmetric: ``(B,)`` bool, rows compared up to a turn about y.

    Returns:
        ``(B,)`` squared distances (unitless).
    """
    B = R_gt.shape[0]
    if tuple(R_pred.shape) != (B, 3, 3) or tuple(R_gt.shape) != (B, 3, 3):
        raise InputError(
            f"rotation_loss: expected R_pred and R_gt of shape (B, 3, 3), got "
            f"{tuple(R_pred.shape)} and {tuple(R_gt.shape)}"
        )
    if tuple(symmetric.shape) != (B,):
        raise InputError(
            f"rotation_loss symmetric: expected shape ({B},), got {tuple(symmetric.shape)}"
        )
    full = (R_pred - R_gt).square().sum(dim=(1, 2))
    axis = (R_pred[:, :, 1] - R_gt[:, :, 1]).square().sum(dim=1)
    return torch.where(symmetric.to(torch.bool), axis, full)


def view_canonical_flip(R_gt: Tensor, t_gt: Tensor, rows: Tensor) -> Tensor:
    """Of a pose and its end-over-end turn, the one whose y axis faces the camera.

    For ``rows``, ``R*`` becomes ``R* X`` (``X = diag(1, -1, -1)``, a half-turn about the
    canonical x axis) when ``R*``'s y axis points away from the camera, ``(R* e_y) . t* >
    0``. An object standing on a table seen from above keeps its pose; one lying on its
    side gets the same target whichever end is which, so a view that cannot tell its ends
    apart no longer gets two opposite targets.

    Args:
        R_gt: ``(B, 3, 3)`` rotations, object to camera.
        t_gt: ``(B, 3)`` translations (the camera is at the origin).
        rows: ``(B,)`` bool, the rows that may be turned.

    Returns:
        ``(B, 3, 3)`` rotations.
    """
    away = (R_gt[:, :, 1] * t_gt).sum(dim=1) > 0
    sign = torch.ones_like(R_gt[:, 0])  # (B, 3): the column signs of X, or of I
    sign[:, 1:] = torch.where((rows & away).unsqueeze(1), -1.0, 1.0).to(sign)
    return R_gt * sign.unsqueeze(1)


def quaternion_to_matrix(q: Tensor) -> Tensor:
    """Quaternions ``(w, x, y, z)`` to rotation matrices; non-unit (non-zero) inputs are fine.

    Uses ``2 / |q|^2`` in place of 2, so any non-zero ``q`` gives a proper rotation.

    Args:
        q: ``(..., 4)`` scalar-first quaternions.

    Returns:
        ``(..., 3, 3)`` rotation matrices.
    """
    if q.shape[-1:] != (4,):
        raise InputError(f"quaternion_to_matrix: expected shape (..., 4), got {tuple(q.shape)}")
    w, x, y, z = q.unbind(-1)
    s = 2.0 / (q * q).sum(-1)
    m = [
        1 - s * (y * y + z * z),
        s * (x * y - z * w),
        s * (x * z + y * w),
        s * (x * y + z * w),
        1 - s * (x * x + z * z),
        s * (y * z - x * w),
        s * (x * z - y * w),
        s * (y * z + x * w),
        1 - s * (x * x + y * y),
    ]
    return torch.stack(m, dim=-1).reshape(*q.shape[:-1], 3, 3)


def rotation_6d_to_matrix(d6: Tensor) -> Tensor:
    """The continuous 6D rotation representation (Zhou et al., CVPR 2019) to matrices.

    The first three numbers give the y axis (the symmetry axis of the symmetric
    categories, so its prediction is not bent by the other axis), the last three the x axis
    after Gram-Schmidt against y; z = x cross y.

    Args:
        d6: ``(..., 6)`` unnormalised ``(y_raw, x_raw)``; the two must not be parallel.

    Returns:
        ``(..., 3, 3)`` rotation matrices with columns ``(x, y, z)``.
    """
    if d6.shape[-1:] != (6,):
        raise InputError(f"rotation_6d_to_matrix: expected shape (..., 6), got {tuple(d6.shape)}")
    y = d6[..., :3] / _safe_norm(d6[..., :3]).unsqueeze(-1)
    x = d6[..., 3:] - (d6[..., 3:] * y).sum(-1, keepdim=True) * y
    x = x / _safe_norm(x).unsqueeze(-1)
    z = torch.cross(x, y, dim=-1)
    return torch.stack([x, y, z], dim=-1)

"""DenseFusion-style PointNet: shared per-point 1x1 convolutions, then a global pooling.

The CASS 3D shape encoder and the pose branch's geometric feature extractor (F_geo) are
the *same* :class:`PointNetEncoder` (a Siamese pair sharing weights), see
:mod:`cass.models.cass_net`.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from cass.errors import InputError

__all__ = ["PointNetEncoder", "point_mlp", "pool_points"]


def point_mlp(in_channels: int, widths: Sequence[int]) -> nn.Sequential:
    """Per-point layers ``Conv1d(kernel 1) -> BatchNorm1d -> ReLU`` for each width.

    The convolutions have no bias (the BatchNorm shift replaces it). Input and output are
    channels-first ``(B, C, P)``.

    Args:
        in_channels: C_in.
        widths: output channels of each layer; may be empty (identity).

    Returns:
        A module mapping ``(B, C_in, P)`` to ``(B, widths[-1], P)``.
    """
    layers: list[nn.Module] = []
    c = in_channels
    for w in widths:
        layers += [nn.Conv1d(c, w, 1, bias=False), nn.BatchNorm1d(w), nn.ReLU(inplace=True)]
        c = w
    return nn.Sequential(*layers)


def pool_points(features: Tensor, mode: str) -> Tensor:
    """Pool per-point features ``(B, C, P)`` over the points.

    Args:
        features: ``(B, C, P)`` channels-first features.
        mode: ``"mean"`` (DenseFusion, the CASS release), ``"max"`` (PointNet) or
            ``"mean+max"`` (both, concatenated).

    Returns:
        ``(B, C)`` global features (``(B, 2C)`` for ``"mean+max"``, the mean first).
    """
    if mode == "mean":
        return features.mean(dim=2)
    if mode == "max":
        return features.amax(dim=2)
    if mode == "mean+max":
        return torch.cat([features.mean(dim=2), features.amax(dim=2)], dim=1)
    raise InputError(f"pool: expected 'mean', 'max' or 'mean+max', got {mode!r}")


class PointNetEncoder(nn.Module):
    """PointNet variant of DenseFusion: ``3 -> widths... -> out_dim`` per point, then pooled.

    Every layer is ``Conv1d(k=1) + BatchNorm1d + ReLU``, so the global feature is
    non-negative. With the release widths ``(64, 128, 256, 512)`` and ``out_dim = 1024``
    this is DenseFusion's geometry branch followed by its 256 -> 512 -> 1024 fusion layers.

    Args:
        widths: hidden per-point widths.
        out_dim: C, width of the last per-point layer and of the pooled feature.
        pool: ``"mean"`` (default, as DenseFusion and the CASS release) or ``"max"``.

    Shapes:
        ``forward(points)``: ``(B, P, 3)`` -> ``(B, C)``.
    """

    def __init__(self, widths: Sequence[int], out_dim: int, pool: str = "mean") -> None:
        super().__init__()
        if pool not in ("mean", "max"):
            raise InputError(f"pool: expected 'mean' or 'max', got {pool!r}")
        self.pool = pool
        self.out_dim = int(out_dim)
        self.mlp = point_mlp(3, [*widths, out_dim])

    def forward(self, points: Tensor, pool: str | None = None) -> Tensor:
        """Encode clouds.

        Args:
            points: ``(B, P, 3)`` points (any frame; CASS feeds canonical shapes and
                centred observed patches).
            pool: ``"mean"``, ``"max"`` or ``"mean+max"`` for this call (F_geo may pool
                the shared per-point features differently from the VAE); default the
                encoder's own.

        Returns:
            ``(B, C)`` pooled global features, ``C = out_dim`` (``2 * out_dim`` for
            ``"mean+max"``).
        """
        return pool_points(self.point_features(points), pool or self.pool)

    def point_features(self, points: Tensor) -> Tensor:
        """The per-point features before pooling: ``(B, P, 3)`` -> ``(B, C, P)``."""
        if points.ndim != 3 or points.shape[-1] != 3 or points.shape[1] == 0:
            raise InputError(
                f"PointNetEncoder: expected points of shape (B, P, 3), P > 0, got "
                f"{tuple(points.shape)}"
            )
        return self.mlp(points.transpose(1, 2))

"""The view-factorising RGB-D encoder: DenseFusion's dense fusion, pooled to a CASS code.

Per observed point: the colour feature of its pixel (a :class:`PhotometricCNN` gathered at
``choose``) and its position in the observed patch, centred at the patch centroid (so the
code does not see the translation), each through ``l1 -> l2`` per-point layers,
concatenated, fused by ``f2 -> ... -> N`` per-point layers, pooled over the points and
mapped to the latent by mean / log-variance heads. As the paper says, the global feature
is used, not DenseFusion's per-pixel features.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from cass.errors import InputError
from cass.models.photometric import PhotometricCNN
from cass.models.pointnet import point_mlp, pool_points
from cass.models.vae import Latent, LatentHead

__all__ = ["RGBDEncoder"]


class RGBDEncoder(nn.Module):
    """RGB-D crop + observed points -> CASS code (a :class:`Latent`).

    Args:
        latent_dim: N.
        pho_channels: per-pixel colour channels of the CNN (release 32).
        cnn_dims: the CNN's widths (see :class:`PhotometricCNN`).
        pointnet_dims: ``(l1, l2, f1, f2, ...)``; geometry ``3 -> l1 -> l2`` and colour
            ``pho_channels -> l1 -> l2``, concatenated (``2 * l2``, the ``f1`` slot), then
            ``f2 -> ... -> N``.
        pool: ``"mean"``, ``"max"`` or ``"mean+max"`` over the points (the last gives
            the latent heads ``2N`` features, the mean first).
        variational: Gaussian heads with sampling (VAE) or a deterministic code.
        logvar_init: initial bias of the log-variance head.

    Shapes:
        ``forward(rgb, choose, points)``: ``(B, 3, H, W)``, ``(B, P)``, ``(B, P, 3)`` ->
        :class:`Latent` of ``(B, N)`` tensors.
    """

    def __init__(
        self,
        latent_dim: int,
        pho_channels: int,
        cnn_dims: Sequence[int],
        pointnet_dims: Sequence[int],
        pool: str = "mean",
        variational: bool = True,
        logvar_init: float = 0.0,
    ) -> None:
        super().__init__()
        dims = [int(d) for d in pointnet_dims]
        if len(dims) < 3:
            raise InputError(f"pointnet_dims: expected at least 3 widths, got {dims}")
        if pool not in ("mean", "max", "mean+max"):
            raise InputError(f"pool: expected 'mean', 'max' or 'mean+max', got {pool!r}")
        self.pool = pool
        self.cnn = PhotometricCNN(pho_channels, cnn_dims)
        self.geometry = point_mlp(3, dims[:2])
        self.colour = point_mlp(pho_channels, dims[:2])
        self.fusion = point_mlp(2 * dims[1], [*dims[3:], latent_dim])
        pooled_dim = 2 * latent_dim if pool == "mean+max" else latent_dim
        self.head = LatentHead(pooled_dim, latent_dim, variational, logvar_init)
        if pool == "mean+max":
            # The heads start on the mean alone and learn to use the max. The max of 500
            # BatchNorm-ed features reached 17-67, and default-initialised weights on it
            # gave log-variances of 26 within two Adam steps and Chamfer spikes of 1e5 m^2
            # from scratch; warm starts, which widen the heads with zero weights, never did.
            for linear in (self.head.mu, self.head.logvar):
                if linear is not None:
                    nn.init.zeros_(linear.weight[:, latent_dim:])

    def forward(self, rgb: Tensor, choose: Tensor, points: Tensor) -> Latent:
        """Encode one RGB-D observation per row.

        Args:
            rgb: ``(B, 3, H, W)`` normalised colour crops.
            choose: ``(B, P)`` long flat indices (``row * W + col``) of the points' pixels.
            points: ``(B, P, 3)`` observed points in the camera frame, metres (centred
                here, at their centroid).

        Returns:
            :class:`Latent` with ``(B, N)`` code, mean and log-variance.
        """
        if points.ndim != 3 or points.shape[-1] != 3 or tuple(choose.shape) != points.shape[:2]:
            raise InputError(
                f"RGBDEncoder: expected points (B, P, 3) and choose (B, P), got "
                f"{tuple(points.shape)} and {tuple(choose.shape)}"
            )
        centred = points - points.mean(dim=1, keepdim=True)
        colour = self.colour(self.cnn.at_pixels(rgb, choose))
        geometry = self.geometry(centred.transpose(1, 2))
        fused = self.fusion(torch.cat([geometry, colour], dim=1))
        return self.head(pool_points(fused, self.pool))

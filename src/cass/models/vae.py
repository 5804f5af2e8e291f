"""The shape VAE's encoder side: a PointNet, Gaussian heads, reparameterised sampling.

The decoder (:class:`cass.models.FoldingDecoder`) is shared with the RGB-D encoder and
lives in :class:`cass.models.CassNet`. :class:`LatentHead` is used by both encoders, so the
``no_vae`` ablation makes both of them plain (deterministic) auto-encoder encoders.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor, nn

from cass.errors import InputError
from cass.losses import kl_divergence
from cass.models.pointnet import PointNetEncoder

__all__ = ["Latent", "LatentHead", "ShapeVAE"]


class Latent(NamedTuple):
    """An encoder's output.

    Attributes:
        code: ``(B, N)`` the code to decode: a posterior sample in training mode, the mean
            in eval mode, and always the mean for a deterministic head.
        mu: ``(B, N)`` posterior mean (the code used at inference).
        logvar: ``(B, N)`` posterior log-variance, or ``None`` for a deterministic head.
    """

    code: Tensor
    mu: Tensor
    logvar: Tensor | None

    def kl(self) -> Tensor:
        """KL to N(0, I), summed over channels, mean over the batch; 0 when deterministic."""
        if self.logvar is None:
            return self.mu.new_zeros(())
        return kl_divergence(self.mu, self.logvar)


class LatentHead(nn.Module):
    """Linear mean and log-variance heads with reparameterised sampling.

    In training mode ``code = mu + eps * exp(logvar / 2)``, ``eps ~ N(0, I)``; in eval mode
    ``code = mu``. With ``variational=False`` there is no log-variance head and the code is
    always the mean.

    Args:
        in_dim: C, width of the global feature.
        latent_dim: N.
        variational: whether to sample (VAE) or not (plain auto-encoder).
        logvar_init: initial bias of the log-variance head (its weights keep the default
            initialisation).

    Shapes:
        ``forward(feature)``: ``(B, C)`` -> :class:`Latent` of ``(B, N)`` tensors.
    """

    def __init__(
        self, in_dim: int, latent_dim: int, variational: bool = True, logvar_init: float = 0.0
    ) -> None:
        super().__init__()
        self.variational = bool(variational)
        self.mu = nn.Linear(in_dim, latent_dim)
        self.logvar = nn.Linear(in_dim, latent_dim) if variational else None
        if self.logvar is not None:
            nn.init.constant_(self.logvar.bias, float(logvar_init))

    def forward(self, feature: Tensor) -> Latent:
        """Map a global feature ``(B, C)`` to a :class:`Latent` with ``(B, N)`` tensors."""
        mu = self.mu(feature)
        if self.logvar is None:
            return Latent(mu, mu, None)
        logvar = self.logvar(feature)
        if self.training:
            code = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar)
        else:
            code = mu
        return Latent(code, mu, logvar)


class ShapeVAE(nn.Module):
    """The 3D shape encoder: a :class:`PointNetEncoder` and a :class:`LatentHead`.

    ``encoder`` is the PointNet shared (Siamese) with the pose branch's F_geo.

    Args:
        encoder: the PointNet; its ``out_dim`` is the heads' input width.
        latent_dim: N.
        variational: VAE (``True``) or plain auto-encoder (``no_vae``).
        logvar_init: initial bias of the log-variance head.

    Shapes:
        ``forward(shapes)``: ``(B, M, 3)`` canonical metric clouds -> :class:`Latent`
        of ``(B, N)`` tensors.
    """

    def __init__(
        self,
        encoder: PointNetEncoder,
        latent_dim: int,
        variational: bool = True,
        logvar_init: float = 0.0,
    ) -> None:
        super().__init__()
        self.encoder = encoder
        self.head = LatentHead(encoder.out_dim, latent_dim, variational, logvar_init)

    def forward(self, shapes: Tensor) -> Latent:
        """Encode canonical clouds ``(B, M, 3)`` to a :class:`Latent` ``(B, N)``."""
        if shapes.ndim != 3 or shapes.shape[-1] != 3:
            raise InputError(
                f"ShapeVAE: expected shapes of shape (B, M, 3), got {tuple(shapes.shape)}"
            )
        return self.head(self.encoder(shapes))

"""The segmenter's training losses: weighted cross-entropy, heatmap MSE, offset L1."""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["segmentation_losses"]


def segmentation_losses(
    out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor], weights
) -> dict[str, torch.Tensor]:
    """Losses of one batch.

    Args:
        out: the network's ``semantic (B, 1 + C, h, w)``, ``center (B, 1, h, w)`` and
            ``offset (B, 2, h, w)``.
        batch: targets ``semantic (B, h, w)`` int64, ``center (B, h, w)``,
            ``offset (B, 2, h, w)``, ``foreground (B, h, w)`` bool.
        weights: a :class:`~cass.segmentation.config.SegLossConfig`.

    Returns:
        ``{"loss", "semantic", "center", "offset"}`` scalars; ``loss`` is the weighted sum.
    """
    fg = batch["foreground"].float()
    pixel_w = 1.0 + (weights.foreground_weight - 1.0) * fg
    ce = F.cross_entropy(out["semantic"].float(), batch["semantic"], reduction="none")
    semantic = (ce * pixel_w).sum() / pixel_w.sum()
    center = F.mse_loss(out["center"][:, 0].float(), batch["center"])
    l1 = (out["offset"].float() - batch["offset"]).abs().sum(dim=1)
    offset = (l1 * fg).sum() / fg.sum().clamp(min=1.0)
    loss = weights.semantic * semantic + weights.center * center + weights.offset * offset
    return {"loss": loss, "semantic": semantic, "center": center, "offset": offset}

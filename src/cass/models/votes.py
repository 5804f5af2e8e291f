"""One pose from the dense pose head's per-point votes.

DenseFusion keeps the most confident vote. The bundled model's confidences are nearly
uniform over an object's votes (measured as the effective number of votes, ``1 / sum w^2``
of the normalised confidences: docs/results.md, Design choices), so that vote is close to
a random one; the votes themselves agree within a degree or two. Their mean is a less noisy
estimate, and taking only the votes near their median translation keeps the stray ones
(points of an imperfect mask on the table or a neighbour) out of it.
"""

from __future__ import annotations

import torch
from torch import Tensor

from cass.errors import InputError

__all__ = ["nearest_rotation", "pool_votes"]


def _at_least_float32(x: Tensor) -> Tensor:
    return x.float() if x.dtype in (torch.float16, torch.bfloat16) else x


def nearest_rotation(M: Tensor) -> Tensor:
    """The rotations nearest to ``M`` in the Frobenius norm (SVD, determinant +1).

    Args:
        M: ``(B, 3, 3)`` matrices, e.g. weighted sums of rotations (their chordal mean).

    Returns:
        ``(B, 3, 3)`` rotations, in ``M``'s dtype (computed in float32 at least).
    """
    work = _at_least_float32(M)
    U, _, Vh = torch.linalg.svd(work)
    sign = torch.ones_like(work[:, 0])  # (B, 3)
    sign[:, 2] = torch.det(U @ Vh)
    return (U * sign.unsqueeze(1) @ Vh).to(M.dtype)


@torch.no_grad()
def pool_votes(R: Tensor, t: Tensor, confidence: Tensor, radius: float) -> tuple[Tensor, Tensor]:
    """One pose per object from its votes (not differentiable: training uses the votes).

    With ``radius > 0``: the confidence-weighted mean of the votes whose translation lies
    within ``radius`` of the per-axis median of all the object's vote translations (the
    lower of the two middle values for an even count; the rotations' chordal mean,
    projected onto SO(3)); when none does, the most confident vote. With ``radius == 0``:
    the most confident vote (DenseFusion's rule).

    Args:
        R: ``(B, S, 3, 3)`` each vote's rotation.
        t: ``(B, S, 3)`` each vote's translation, metres.
        confidence: ``(B, S)`` each vote's confidence, positive.
        radius: metres.

    Returns:
        ``R (B, 3, 3)`` and ``t (B, 3)``.
    """
    if radius < 0:
        raise InputError(f"pool_votes: radius must be >= 0 metres, got {radius}")
    rows = torch.arange(R.shape[0], device=R.device)
    best = confidence.argmax(dim=1)
    if radius == 0:
        return R[rows, best], t[rows, best]
    centre = t.median(dim=1).values  # (B, 3)
    near = (t - centre.unsqueeze(1)).norm(dim=2) <= radius  # (B, S)
    near[rows, best] |= ~near.any(dim=1)
    # a half-precision confidence can underflow to exactly 0
    w = _at_least_float32(confidence).clamp_min(1e-12) * near
    w = w / w.sum(dim=1, keepdim=True)
    t_mean = (w.unsqueeze(2) * _at_least_float32(t)).sum(dim=1).to(t.dtype)
    R_mean = nearest_rotation((w[:, :, None, None] * _at_least_float32(R)).sum(dim=1))
    return R_mean.to(R.dtype), t_mean

"""FoldingNet-style decoder: two folds warp a fixed template into a metric canonical cloud.

Each fold is FoldingNet's three-layer perceptron ``[code, point] -> H -> H -> 3``. The first
layer's input is a concatenation, so its output splits into ``W_c code + W_p point``: the
code's part is computed once per shape ``(B, H)`` and broadcast over the M points instead
of concatenating the code to every point (measured: a VAE step twice as fast on CPU).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor, nn

from cass.errors import InputError

__all__ = ["FoldingDecoder", "template_points"]


def template_points(kind: str, n: int, axes: Sequence[float] = (1.0, 0.75, 0.5)) -> Tensor:
    """Deterministic template: ``n`` points on a sphere or ellipsoid surface.

    A Fibonacci lattice on the unit sphere (near-uniform spacing, the same for every call),
    scaled by ``axes`` for the ellipsoid. The scale is unit-like on purpose: the template is
    a network input, not a metric shape.

    Args:
        kind: ``"ellipsoid"`` (semi-axes ``axes``) or ``"sphere"`` (unit radius).
        n: number of points M.
        axes: the ellipsoid's semi-axes ``(a_x, a_y, a_z)``.

    Returns:
        ``(n, 3)`` float32 points.
    """
    if kind not in ("ellipsoid", "sphere"):
        raise InputError(f"template: expected 'ellipsoid' or 'sphere', got {kind!r}")
    i = torch.arange(n, dtype=torch.float64) + 0.5
    y = 1.0 - 2.0 * i / n
    r = (1.0 - y * y).clamp_min(0.0).sqrt()
    phi = i * (math.pi * (3.0 - math.sqrt(5.0)))
    pts = torch.stack([r * torch.cos(phi), y, r * torch.sin(phi)], dim=1)
    if kind == "ellipsoid":
        pts = pts * torch.tensor([float(a) for a in axes], dtype=torch.float64)
    return pts.to(torch.float32)


class _Fold(nn.Module):
    """One fold: ``relu(W_c code + W_p p + b) -> relu(H -> H) -> 3`` for every point p."""

    def __init__(self, latent_dim: int, hidden: int) -> None:
        super().__init__()
        self.code_in = nn.Linear(latent_dim, hidden)
        self.point_in = nn.Linear(3, hidden, bias=False)
        self.hidden = nn.Linear(hidden, hidden)
        self.out = nn.Linear(hidden, 3)

    def forward(self, code: Tensor, points: Tensor) -> Tensor:
        # code (B, N); points (B or 1, M, 3) -> (B, M, 3)
        # in-place ReLUs: neither the sum's nor the linear layer's backward needs its output
        h = (self.code_in(code).unsqueeze(1) + self.point_in(points)).relu_()
        return self.out(self.hidden(h).relu_())


class FoldingDecoder(nn.Module):
    """Two FoldingNet folds conditioned on a code: ``(B, N) -> (B, M, 3)``.

    Fold 1 maps (code, template point) to a 3D point; fold 2 maps (code, fold-1 point) to
    the output. Linear layers with ReLU, no normalisation (as in FoldingNet). The template
    is a buffer, so it follows the module's device and dtype and is saved in checkpoints.

    Args:
        latent_dim: N.
        n_points: M, template size = output size.
        hidden: H, hidden width of each fold (paper 512).
        template: ``"ellipsoid"`` or ``"sphere"``.
        template_axes: the ellipsoid's semi-axes.

    Shapes:
        ``forward(code)``: ``(B, N)`` -> ``(B, M, 3)``, a canonical cloud in metres;
        ``forward(code, template)`` with a ``(m, 3)`` template: ``(B, m, 3)``.
    """

    template: Tensor

    def __init__(
        self,
        latent_dim: int,
        n_points: int,
        hidden: int = 512,
        template: str = "ellipsoid",
        template_axes: Sequence[float] = (1.0, 0.75, 0.5),
    ) -> None:
        super().__init__()
        self.latent_dim = int(latent_dim)
        self.register_buffer("template", template_points(template, n_points, template_axes))
        self.fold1 = _Fold(latent_dim, hidden)
        self.fold2 = _Fold(latent_dim, hidden)

    def forward(self, code: Tensor, template: Tensor | None = None) -> Tensor:
        """Decode codes.

        Args:
            code: ``(B, N)`` CASS codes.
            template: ``(m, 3)`` points to fold instead of :attr:`template` (default). Each
                point is folded on its own, so rows of the template give the same rows of
                the cloud.

        Returns:
            ``(B, M, 3)`` canonical clouds, metres (``(B, m, 3)`` with ``template``).
        """
        if code.ndim != 2 or code.shape[1] != self.latent_dim:
            raise InputError(
                f"FoldingDecoder: expected a code of shape (B, {self.latent_dim}), got "
                f"{tuple(code.shape)}"
            )
        template = self.template if template is None else template
        first = self.fold1(code, template.unsqueeze(0))
        return self.fold2(code, first)

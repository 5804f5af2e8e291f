"""Per-pixel colour features: a small U-Net-like encoder-decoder in plain ``torch.nn``.

Used twice in CASS, with separate weights: inside the RGB-D encoder (DenseFusion's
per-pixel colour embedding, gathered at the observed points' pixels) and as the pose
branch's photometric feature F_pho (:class:`PhotometricFeature`: averaged over the
object's pixels and projected to N). ``torchvision`` cannot be used beside our torch
build, so there is no pretrained ResNet; this network trains from scratch.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from cass.errors import InputError

__all__ = ["PhotometricCNN", "PhotometricFeature", "gather_pixels"]


def _conv_bn_relu(c_in: int, c_out: int, stride: int = 1, kernel: int = 3) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, kernel, stride=stride, padding=kernel // 2, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


def gather_pixels(features: Tensor, choose: Tensor) -> Tensor:
    """Per-pixel features at flat pixel indices.

    Args:
        features: ``(B, C, H, W)`` feature maps.
        choose: ``(B, P)`` long indices into the ``H * W`` pixels (row-major,
            ``row * W + col``), one per observed point.

    Returns:
        ``(B, C, P)`` the features of the chosen pixels.

    Raises:
        InputError: on a shape mismatch or an index outside ``[0, H * W)``.
    """
    B, C, H, W = features.shape
    if choose.ndim != 2 or choose.shape[0] != B or choose.dtype != torch.long:
        raise InputError(
            f"choose: expected a long tensor of shape ({B}, P), got {choose.dtype} "
            f"{tuple(choose.shape)}"
        )
    if choose.numel() and (int(choose.min()) < 0 or int(choose.max()) >= H * W):
        raise InputError(
            f"choose: pixel indices must lie in [0, {H * W}) for {H}x{W} crops, got "
            f"[{int(choose.min())}, {int(choose.max())}]"
        )
    flat = features.reshape(B, C, H * W)
    return torch.gather(flat, 2, choose.unsqueeze(1).expand(B, C, choose.shape[1]))


class PhotometricCNN(nn.Module):
    """Encoder-decoder giving per-pixel features at the input resolution.

    Encoder: a full-resolution ``3x3 conv`` then, for each further width, a stride-2
    ``3x3 conv`` and a ``3x3 conv``. Decoder: bilinear upsampling to the next finer level,
    concatenation with that level's encoder features (skip connection) and a ``1x1 conv``
    (FPN-like; ``3x3`` convolutions here made the whole CNN twice as slow on CPU);
    finally a ``1x1 conv`` to ``out_channels``. Every convolution is followed by
    BatchNorm + ReLU (so the output is non-negative). Upsampling targets the skip's exact
    size, so any ``H, W`` works (no divisibility requirement, no padding).

    Args:
        out_channels: C, channels of the per-pixel features.
        widths: channels at full resolution, 1/2, 1/4, ... (at least two).
        in_channels: input channels (3 for RGB).

    Shapes:
        ``forward(rgb)``: ``(B, 3, H, W)`` -> ``(B, C, H, W)``;
        ``at_pixels(rgb, choose)``: ``(B, 3, H, W)``, ``(B, P)`` long -> ``(B, C, P)``.
    """

    def __init__(self, out_channels: int, widths: Sequence[int], in_channels: int = 3) -> None:
        super().__init__()
        widths = [int(w) for w in widths]
        if len(widths) < 2:
            raise InputError(f"PhotometricCNN widths: expected at least 2, got {widths}")
        self.in_channels = in_channels
        self.stem = _conv_bn_relu(in_channels, widths[0])
        self.down = nn.ModuleList(
            nn.Sequential(_conv_bn_relu(a, b, stride=2), _conv_bn_relu(b, b))
            for a, b in zip(widths[:-1], widths[1:], strict=True)
        )
        self.up = nn.ModuleList(
            _conv_bn_relu(widths[i + 1] + widths[i], widths[i], kernel=1)
            for i in reversed(range(len(widths) - 1))
        )
        self.head = _conv_bn_relu(widths[0], out_channels, kernel=1)

    def forward(self, rgb: Tensor) -> Tensor:
        """Per-pixel features.

        Args:
            rgb: ``(B, 3, H, W)`` normalised colour crops.

        Returns:
            ``(B, C, H, W)`` features.
        """
        skips = self._encode(rgb)
        y = skips.pop()
        for block in self.up:
            skip = skips.pop()
            y = F.interpolate(y, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            y = block(torch.cat([y, skip], dim=1))
        return self.head(y)

    def at_pixels(self, rgb: Tensor, choose: Tensor) -> Tensor:
        """The features of chosen pixels: ``gather_pixels(self(rgb), choose)``.

        In eval mode (the same values up to float rounding) this computes less: the
        finest level's layers (the last decoder block and the head, both per pixel once
        BatchNorm uses its running statistics) and the upsampling into it run on the
        chosen pixels alone, not on all ``H * W``; each coarser decoder block applies its
        1x1 convolution's upsampled-input part before the upsampling (see
        :func:`_up_block_commuted`); and the maps are channels-last (mkldnn's layout,
        which also spares the upsampling its layout copies on CPU). In training mode
        (BatchNorm statistics over every pixel) it is the full :meth:`forward`, gathered.

        Args:
            rgb: ``(B, 3, H, W)`` normalised colour crops.
            choose: ``(B, P)`` long flat pixel indices (``row * W + col``).

        Returns:
            ``(B, C, P)`` features.
        """
        if self.training:
            return gather_pixels(self(rgb), choose)
        skips = self._encode(rgb, torch.channels_last)
        y = skips.pop()
        for block in self.up[:-1]:
            y = _up_block_commuted(block, y, skips.pop())
        skip = gather_pixels(skips.pop(), choose)  # checks choose
        up = _bilinear_at(y, rgb.shape[-2:], choose)
        x = torch.cat([up, skip], dim=1).unsqueeze(3)  # (B, w1 + w0, P, 1)
        return self.head(self.up[-1](x)).squeeze(3)

    def _encode(
        self, rgb: Tensor, layout: torch.memory_format = torch.preserve_format
    ) -> list[Tensor]:
        """The encoder's maps, full resolution first: ``(B, w_i, H / 2^i, W / 2^i)``, in
        memory ``layout``."""
        if rgb.ndim != 4 or rgb.shape[1] != self.in_channels:
            raise InputError(
                f"PhotometricCNN: expected rgb of shape (B, {self.in_channels}, H, W), got "
                f"{tuple(rgb.shape)}"
            )
        if layout is not torch.preserve_format:
            rgb = rgb.contiguous(memory_format=layout)
        skips = [self.stem(rgb)]
        for block in self.down:
            skips.append(block(skips[-1]))
        return skips


def _up_block_commuted(block: nn.Sequential, y: Tensor, skip: Tensor) -> Tensor:
    """A decoder block ``block(cat[upsample(y), skip])`` with its 1x1 convolution's ``y``
    columns applied before the upsampling.

    Both are linear, one across channels and one across pixels, so they commute: the
    ``y`` part is computed at the coarse resolution, the upsampling carries the block's
    output channels instead of ``y``'s, and no concatenated map is built.

    Args:
        block: 1x1 convolution (no bias) on ``C_y + C_s`` channels, BatchNorm, ReLU.
        y: ``(B, C_y, h, w)`` the coarser level's features.
        skip: ``(B, C_s, H, W)`` this level's encoder features.

    Returns:
        ``(B, C_out, H, W)``.
    """
    conv, norm, relu = block
    c = y.shape[1]
    z = F.conv2d(y, conv.weight[:, :c])
    z = F.interpolate(z, size=skip.shape[-2:], mode="bilinear", align_corners=False)
    return relu(norm(z.add_(F.conv2d(skip, conv.weight[:, c:]))))


def _bilinear_at(y: Tensor, size: tuple[int, int], choose: Tensor) -> Tensor:
    """``F.interpolate(y, size, mode="bilinear", align_corners=False)`` at chosen pixels.

    Args:
        y: ``(B, C, h, w)`` feature maps.
        size: ``(H, W)``, the upsampled size.
        choose: ``(B, P)`` long flat indices into the ``H * W`` upsampled pixels.

    Returns:
        ``(B, C, P)`` the upsampled features at those pixels.
    """
    (h, w), (H, W) = y.shape[-2:], size
    acc = torch.promote_types(y.dtype, torch.float32)  # the kernel's accumulation type

    def source(dst: Tensor, n_in: int, n_out: int) -> tuple[Tensor, Tensor, Tensor]:
        # PyTorch's source index for align_corners=False
        real = ((dst.to(acc) + 0.5) * (n_in / n_out) - 0.5).clamp_min(0.0)
        low = real.long()
        high = low + (low < n_in - 1).long()
        return low, high, (real - low).to(y.dtype).unsqueeze(1)

    y0, y1, wy = source(choose // W, h, H)
    x0, x1, wx = source(choose % W, w, W)
    flat = y.reshape(*y.shape[:2], h * w)

    def at(row: Tensor, col: Tensor) -> Tensor:
        index = (row * w + col).unsqueeze(1).expand(-1, y.shape[1], -1)
        return torch.gather(flat, 2, index)

    top = (1 - wx) * at(y0, x0) + wx * at(y0, x1)
    bottom = (1 - wx) * at(y1, x0) + wx * at(y1, x1)
    return (1 - wy) * top + wy * bottom


class PhotometricFeature(nn.Module):
    """F_pho: a separate :class:`PhotometricCNN`, averaged over the object's pixels, to N.

    The average runs over the ``P`` chosen pixels (``choose``; a pixel chosen twice counts
    twice), then a linear layer projects the ``C`` channels to N (``project``; without it,
    the paper's form, ``C`` must be N).

    Args:
        latent_dim: N.
        channels: C, per-pixel channels of the CNN.
        widths: the CNN's widths (see :class:`PhotometricCNN`).
        project: the linear layer to N (otherwise the average is F_pho).

    Shapes:
        ``forward(rgb, choose)``: ``(B, 3, H, W)``, ``(B, P)`` -> ``(B, N)``.
    """

    def __init__(
        self, latent_dim: int, channels: int, widths: Sequence[int], project: bool = True
    ) -> None:
        super().__init__()
        if not project and channels != latent_dim:
            raise InputError(
                f"PhotometricFeature: without a projection the {channels} pixel channels "
                f"must equal latent_dim={latent_dim}"
            )
        self.cnn = PhotometricCNN(channels, widths)
        # project=False: the paper's F_pho, the average of N-channel pixel features
        self.proj = nn.Linear(channels, latent_dim) if project else nn.Identity()

    def forward(self, rgb: Tensor, choose: Tensor) -> Tensor:
        """Photometric pose feature.

        Args:
            rgb: ``(B, 3, H, W)`` normalised colour crops.
            choose: ``(B, P)`` long flat pixel indices of the object's points.

        Returns:
            ``(B, N)`` F_pho.
        """
        return self.with_pixels(rgb, choose)[0]

    def with_pixels(self, rgb: Tensor, choose: Tensor) -> tuple[Tensor, Tensor]:
        """F_pho and the per-pixel features it averages (for the dense head's votes).

        Args:
            rgb: ``(B, 3, H, W)`` normalised colour crops.
            choose: ``(B, P)`` long flat pixel indices of the object's points.

        Returns:
            ``(B, N)`` F_pho and ``(B, C, P)`` the CNN's features at the chosen pixels.
        """
        pixels = self.cnn.at_pixels(rgb, choose)
        return self.proj(pixels.mean(dim=2)), pixels

"""The segmentation network: a small encoder-decoder CNN with Panoptic-DeepLab-style heads.

Input ``(B, 5, H, W)`` (normalised RGB, normalised depth, depth validity; see
:mod:`cass.segmentation.inputs`). The encoder halves the resolution five times (stride-2
3x3 convolutions, BatchNorm, ReLU, a residual 3x3 block per stage, a global-context branch at
the bottom); the decoder climbs back to stride ``out_stride`` (2 or 4) through skip
connections. Three heads share the decoder:

- ``semantic``: ``(B, 1 + C, h, w)`` logits, background first, then the C categories;
- ``center``: ``(B, 1, h, w)`` instance-centre heatmap (regressed Gaussians, peak 1);
- ``offset``: ``(B, 2, h, w)`` ``(dy, dx)`` from each pixel to its instance's centre, in
  output pixels.

``h, w = ceil(H / out_stride), ceil(W / out_stride)``. Any input size works (the decoder
resamples to each skip's size).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from cass.errors import InputError, check_known_keys

__all__ = ["NetConfig", "SegNet", "IN_CHANNELS", "fuse_batchnorm"]

IN_CHANNELS = 5


@dataclass(frozen=True)
class NetConfig:
    """Widths of the network.

    Attributes:
        widths: channels of the encoder stages at strides 2, 4, 8, 16, 32.
        decoder: channels of the decoder at strides 16, 8, 4, 2 (the last ones used depend
            on ``out_stride``).
        head: channels of each head's 3x3 layer.
        out_stride: resolution of the heads relative to the input (2 or 4).
        num_classes: categories (the semantic head has ``1 + num_classes`` channels).
    """

    widths: tuple[int, ...] = (16, 32, 48, 64, 96)
    decoder: tuple[int, ...] = (64, 48, 32, 24)
    head: int = 24
    out_stride: int = 2
    num_classes: int = 6

    def __post_init__(self) -> None:
        if len(self.widths) != 5 or len(self.decoder) != 4:
            raise InputError(
                f"model.widths={list(self.widths)} / model.decoder={list(self.decoder)}: "
                "expected 5 encoder and 4 decoder widths"
            )
        if self.out_stride not in (2, 4):
            raise InputError(f"model.out_stride={self.out_stride}: expected 2 or 4")
        if self.num_classes < 1:
            raise InputError(f"model.num_classes={self.num_classes}: expected >= 1")

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> NetConfig:
        check_known_keys("model", d, cls)
        d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**d)


def conv_bn(c_in: int, c_out: int, stride: int = 1, k: int = 3) -> nn.Sequential:
    """``k x k`` convolution (no bias), BatchNorm, ReLU."""
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, k, stride, k // 2, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


class Residual(nn.Module):
    """``x + BN(conv(x))`` followed by ReLU (one 3x3 layer, width kept)."""

    def __init__(self, c: int):
        super().__init__()
        self.conv = nn.Conv2d(c, c, 3, 1, 1, bias=False)
        self.bn = nn.BatchNorm2d(c)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(x + self.bn(self.conv(x)))


class SegNet(nn.Module):
    """Encoder-decoder with semantic, centre and offset heads (see the module doc)."""

    def __init__(self, cfg: NetConfig | None = None):
        super().__init__()
        self.cfg = cfg = cfg or NetConfig()
        w = cfg.widths
        chans = (IN_CHANNELS, *w)
        self.stages = nn.ModuleList(
            nn.Sequential(conv_bn(chans[i], chans[i + 1], stride=2), Residual(chans[i + 1]))
            for i in range(5)
        )
        self.context = nn.Sequential(nn.Conv2d(w[4], w[4], 1), nn.ReLU(inplace=True))
        n_up = 4 if cfg.out_stride == 2 else 3
        ups, c_prev = [], w[4]
        for j in range(n_up):
            skip = w[3 - j]
            ups.append(conv_bn(c_prev + skip, cfg.decoder[j]))
            c_prev = cfg.decoder[j]
        self.ups = nn.ModuleList(ups)
        self.semantic = self._head(c_prev, 1 + cfg.num_classes)
        self.center = self._head(c_prev, 1)
        self.offset = self._head(c_prev, 2)
        nn.init.constant_(self.center[-1].bias, -0.05)

    def _head(self, c_in: int, c_out: int) -> nn.Sequential:
        return nn.Sequential(conv_bn(c_in, self.cfg.head), nn.Conv2d(self.cfg.head, c_out, 1))

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Args: x ``(B, 5, H, W)``. Returns ``{"semantic", "center", "offset"}`` (module doc)."""
        if x.ndim != 4 or x.shape[1] != IN_CHANNELS:
            raise InputError(
                f"SegNet input: expected (B, {IN_CHANNELS}, H, W), got {tuple(x.shape)}"
            )
        feats = []
        for stage in self.stages:
            x = stage(x)
            feats.append(x)
        x = x + self.context(x.mean(dim=(2, 3), keepdim=True))
        for j, up in enumerate(self.ups):
            skip = feats[3 - j]
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            x = up(torch.cat([x, skip], dim=1))
        return {"semantic": self.semantic(x), "center": self.center(x), "offset": self.offset(x)}


def _fold(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> nn.Conv2d:
    """A convolution computing ``bn(conv(x))`` (BatchNorm in eval mode)."""
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    fused = nn.Conv2d(
        conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding
    )
    bias = conv.bias if conv.bias is not None else torch.zeros_like(bn.running_mean)
    with torch.no_grad():
        fused.weight.copy_(conv.weight * scale[:, None, None, None])
        fused.bias.copy_((bias - bn.running_mean) * scale + bn.bias)
    return fused


@torch.no_grad()
def fuse_batchnorm(net: SegNet) -> SegNet:
    """Fold every BatchNorm into the convolution before it, in place, for inference
    (same outputs in eval mode up to rounding, ~15% faster on a CPU). Returns ``net`` in
    eval mode; it can no longer be trained."""
    net.eval()
    for module in net.modules():
        if isinstance(module, nn.Sequential):
            for i in range(len(module) - 1):
                if isinstance(module[i], nn.Conv2d) and isinstance(module[i + 1], nn.BatchNorm2d):
                    module[i] = _fold(module[i], module[i + 1])
                    module[i + 1] = nn.Identity()
        elif isinstance(module, Residual) and isinstance(module.bn, nn.BatchNorm2d):
            module.conv = _fold(module.conv, module.bn)
            module.bn = nn.Identity()
    return net

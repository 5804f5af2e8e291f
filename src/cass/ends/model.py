"""The end network: is a lying bottle's, can's or mug's pose estimate on the wrong end?

A bottle, can or mug lying on its side has a look-alike pose: the same object turned end
over end. The CASS network and the depth tell the two apart badly (measured:
docs/results.md, Design choices), while the colours and the shape of the ends (a neck, a
lid, a printed title above the middle, an opening) tell them apart often.

The input is the object's observed depth points with their colours, in the object frame of
a pose estimate: :func:`end_input`. The output is one logit per object, above 0 when the
estimate's ``+y`` end is the wrong one, that is when its look-alike turn
:data:`LOOK_ALIKE` (the half turn about its own ``x`` axis, which swaps ``+y`` and ``-y``)
is nearer the truth. For bottles and cans, symmetric about ``y``, every half turn about an
axis across ``y`` is that turn up to a turn about ``y``, which the network is trained to
ignore. A PointNet (per-point 1x1 convolutions, max- and mean-pooled) reads the points;
the pooled feature and the category's one-hot go through an MLP with one output per
category.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from cass.errors import InputError
from cass.geometry.rotations import HALF_TURN_X

__all__ = ["END_CATEGORIES", "LOOK_ALIKE", "EndNetConfig", "EndNet", "end_input"]

END_CATEGORIES = ("bottle", "can", "mug")  # the categories whose lying ends are asked
LOOK_ALIKE = HALF_TURN_X  # object frame: the end-over-end turn, R @ LOOK_ALIKE


@dataclass(frozen=True)
class EndNetConfig:
    """Sizes of :class:`EndNet`.

    Attributes:
        width: channels of the PointNet's second layer (the third has twice as many).
        points: observed points per object.
    """

    width: int = 128
    points: int = 256

    def __post_init__(self) -> None:
        for name in ("width", "points"):
            if getattr(self, name) < 1:
                raise InputError(f"ends {name}={getattr(self, name)}: expected >= 1")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


class EndNet(nn.Module):
    """Points in an estimate's object frame -> the logit that the estimate's end is wrong."""

    def __init__(self, config: EndNetConfig | None = None):
        super().__init__()
        self.config = config or EndNetConfig()
        w = self.config.width
        layers, c_in = [], 6
        for c_out in (64, w, 2 * w):
            layers += [nn.Conv1d(c_in, c_out, 1), nn.BatchNorm1d(c_out), nn.ReLU()]
            c_in = c_out
        self.points = nn.Sequential(*layers)
        n = len(END_CATEGORIES)
        self.head = nn.Sequential(
            nn.Linear(4 * w + n, 256), nn.ReLU(), nn.Dropout(0.2), nn.Linear(256, n)
        )

    def forward(self, x: torch.Tensor, category: torch.Tensor) -> torch.Tensor:
        """``x`` ``(B, N, 6)`` from :func:`end_input`, ``category`` ``(B,)`` int64 indices
        into :data:`END_CATEGORIES` -> ``(B,)`` logits."""
        f = self.points(x.transpose(1, 2))
        one_hot = nn.functional.one_hot(category, len(END_CATEGORIES)).to(f.dtype)
        g = torch.cat([f.amax(2), f.mean(2), one_hot], 1)
        return self.head(g).gather(1, category[:, None])[:, 0]


def end_input(
    points: np.ndarray, colors: np.ndarray, R: np.ndarray, t: np.ndarray, size: np.ndarray
) -> np.ndarray:
    """An object's observed points and colours in the object frame of a pose estimate.

    Args:
        points: ``(N, 3)`` camera frame, metres.
        colors: ``(N, 3)`` uint8 RGB of their pixels.
        R: ``(3, 3)`` camera <- object. t: ``(3,)`` the box centre. size: ``(3,)`` the box
            extents, metres.

    Returns:
        ``(N, 6)`` float32: ``R^T (p - t) / |size|`` and the colour in ``[-0.5, 0.5]``.
    """
    diagonal = float(np.linalg.norm(size))
    if not diagonal > 0:
        raise InputError(f"end_input: box size {np.asarray(size).tolist()} has no extent")
    local = (np.asarray(points, np.float64) - t) @ np.asarray(R, np.float64) / diagonal
    rgb = np.asarray(colors, np.float32) / 255.0 - 0.5
    return np.concatenate([local.astype(np.float32), rgb], 1)

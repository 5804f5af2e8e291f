"""The category network: which category a detected object is, from its coloured depth points.

The segmenter's 2D network finds objects well but names bottles, cans and mugs poorly from
colour at 80x60 (measured: docs/results.md, The builtin segmenter). An object's metric size
and 3D shape tell them apart: a can is a short cylinder, a bottle a tall one with a neck, a
mug has a handle. This network reads the depth points of one detection's mask, with their
colours, in metres and centred on their median (so the size stays), and gives ``1 + C``
logits: "not an object of a known category" (a distractor, a piece of the table, a
fragment of an object) and the C categories.

A PointNet (shared 1x1 convolutions, max- and mean-pooled) reads the points; an MLP reads
the pooled feature and the points' spread (their standard deviation along the camera
axes).

With ``table`` (``category.table`` of ``cass train-segmenter``; off by default), each point
also carries its height above the supporting table, a plane fitted to the depth around all
the frame's candidates (:func:`cass.inference.table.fit_table_plane`), and whether a plane
was found. A bottle whose lower half is hidden behind another object still reaches higher
above the table than a can: measured on val, more objects were named right, for 2 to 5 ms
more per frame (docs/results.md, Design choices).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from cass.errors import InputError
from cass.geometry.projection import backproject_mask

__all__ = [
    "CategoryNetConfig",
    "CategoryNet",
    "category_input",
    "table_heights",
    "table_channels",
    "mask_points",
    "MIN_POINTS",
    "HEIGHT_RANGE_M",
]

MIN_POINTS = 20  # a detection with fewer depth points keeps the 2D network's category
HEIGHT_RANGE_M = (-0.05, 0.35)  # heights above the table are clipped to this range
HEIGHT_SCALE = 4.0  # and multiplied by this, to about the range of the other channels


@dataclass(frozen=True)
class CategoryNetConfig:
    """Sizes of :class:`CategoryNet`.

    Attributes:
        width: channels of the PointNet's second layer (the third has twice as many).
        points: depth points read per detection.
        num_classes: the categories C (the output has ``1 + C`` logits).
        table: each point also has its height above the table and a plane-found flag
            (2 more input channels; module doc).
    """

    width: int = 64
    points: int = 256
    num_classes: int = 6
    table: bool = False

    @property
    def in_channels(self) -> int:
        """Channels per point: xyz, RGB, and with ``table`` height and plane flag."""
        return 8 if self.table else 6

    def __post_init__(self) -> None:
        for name in ("width", "points", "num_classes"):
            if getattr(self, name) < 1:
                raise InputError(f"category {name}={getattr(self, name)}: expected >= 1")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> CategoryNetConfig:
        from cass.errors import check_known_keys

        check_known_keys("category network", d, cls)
        return cls(**d)


class CategoryNet(nn.Module):
    """``(B, N, in_channels)`` points from :func:`category_input` -> ``(B, 1 + C)`` logits."""

    def __init__(self, config: CategoryNetConfig | None = None):
        super().__init__()
        self.config = config or CategoryNetConfig()
        w = self.config.width
        layers, c_in = [], self.config.in_channels
        for c_out in (32, w, 2 * w):
            layers += [nn.Conv1d(c_in, c_out, 1), nn.BatchNorm1d(c_out), nn.ReLU()]
            c_in = c_out
        self.points = nn.Sequential(*layers)
        self.head = nn.Sequential(
            nn.Linear(4 * w + 3, 128),
            nn.ReLU(),
            nn.Dropout(0.2),
            nn.Linear(128, 1 + self.config.num_classes),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.points(x.transpose(1, 2))
        spread = x[..., :3].std(1)
        return self.head(torch.cat([f.amax(2), f.mean(2), spread], 1))


def category_input(
    points: np.ndarray,
    colors: np.ndarray,
    n: int,
    rng: np.random.Generator,
    heights: np.ndarray | None = None,
    table: bool = False,
) -> np.ndarray:
    """One detection's network input.

    Args:
        points: ``(P, 3)`` camera-frame depth points of the mask, metres (P >= 1).
        colors: ``(P, 3)`` uint8 RGB of those points.
        n: points to draw (with replacement when P < n).
        rng: the draw.
        heights: ``(P,)`` the points' heights above the table, metres (with ``table``;
            None: no table was found).
        table: add the table channels.

    Returns:
        ``(n, 6)`` float32: xyz minus their median (metres), RGB / 255 - 0.5; with
        ``table`` ``(n, 8)``, then the height clipped to :data:`HEIGHT_RANGE_M` times
        ``HEIGHT_SCALE`` and 1 (0 and 0 without a table).
    """
    pick = rng.choice(len(points), n, replace=len(points) < n)
    xyz = points[pick] - np.median(points, axis=0)
    rgb = colors[pick].astype(np.float32) / 255.0 - 0.5
    channels = [xyz, rgb]
    if table:
        channels.append(table_channels(None if heights is None else heights[pick], n))
    return np.concatenate(channels, 1).astype(np.float32)


def table_channels(heights: np.ndarray | None, n: int) -> np.ndarray:
    """``(..., n, 2)`` float32 table channels of points with heights ``(..., n)`` metres
    (NaN or None: no table): the clipped, scaled height and the plane flag, both 0 without
    a table."""
    if heights is None:
        return np.zeros((n, 2), np.float32)
    found = ~np.isnan(heights)
    h = np.clip(np.where(found, heights, 0.0), *HEIGHT_RANGE_M) * HEIGHT_SCALE
    return np.stack([h * found, found], -1).astype(np.float32)


def table_heights(
    depth: np.ndarray, K: np.ndarray, masks: np.ndarray, points: list[np.ndarray]
) -> list[np.ndarray | None]:
    """Each detection's point heights above the table fitted around all ``masks (M, H, W)``
    (:func:`cass.inference.table.fit_table_plane`): a list of ``(P_j,)`` float64 for
    ``points`` ``[(P_j, 3)]``, or of None when no plane holds."""
    from cass.inference.table import fit_table_plane

    plane = fit_table_plane(depth, K, list(masks))
    return [None if plane is None else plane.height(p) for p in points]


def mask_points(
    depth: np.ndarray, rgb: np.ndarray, K: np.ndarray, mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The depth points ``(P, 3)`` float64 (metres, camera frame) of ``mask (H, W)`` and
    their colours ``(P, 3)`` uint8."""
    points, pixels = backproject_mask(depth, K, mask)
    return points, rgb[pixels[:, 0], pixels[:, 1]]


class CategoryRescorer:
    """A trained :class:`CategoryNet` and how its answer joins the 2D network's.

    For a detection with 2D category probabilities ``q (C,)``, centre peak ``c`` and
    category-network probabilities ``p (1 + C,)`` (``p[0]``: no object of a known
    category), the category probabilities are ``p[1:] * q ** prob_weight``, normalised, and
    the score is ``(1 - p[0]) * max(those) * c ** peak_weight``. Detections with fewer than
    :data:`MIN_POINTS` depth points keep the 2D network's.

    Args:
        net: the network (put in eval mode).
        prob_weight: the exponent of the 2D probabilities (0: the category network alone).
        peak_weight: the exponent of the centre peak (0: it does not enter the score).
        seed: the draw of each detection's points (fixed, so a frame gives one answer).
    """

    def __init__(
        self, net: CategoryNet, prob_weight: float = 1.0, peak_weight: float = 0.0, seed=0
    ):
        self.net = net.eval()
        self.forward = self.net  # cass.onnx.use_onnx swaps in its graph
        self.prob_weight = float(prob_weight)
        self.peak_weight = float(peak_weight)
        self.seed = int(seed)
        self.device = torch.device("cpu")

    def to(self, device) -> CategoryRescorer:
        self.device = torch.device(device)
        self.net.to(self.device)
        return self

    def to_dict(self) -> dict:
        """What an inference file stores (weights as CPU tensors)."""
        return {
            "net": self.net.config.to_dict(),
            "model": {k: v.detach().cpu() for k, v in self.net.state_dict().items()},
            "prob_weight": self.prob_weight,
            "peak_weight": self.peak_weight,
        }

    @classmethod
    def from_dict(cls, d: dict) -> CategoryRescorer:
        net = CategoryNet(CategoryNetConfig.from_dict(d["net"]))
        net.load_state_dict({k: v.float() for k, v in d["model"].items()})
        return cls(net, d["prob_weight"], d["peak_weight"])

    @torch.inference_mode()
    def probabilities(self, inputs: np.ndarray) -> np.ndarray:
        """``(B, N, in_channels)`` inputs of :func:`category_input` -> ``(B, 1 + C)``
        probabilities."""
        x = torch.from_numpy(inputs).to(self.device)
        return torch.softmax(self.forward(x).float(), 1).cpu().numpy().astype(np.float64)

    def combine(
        self, p: np.ndarray, class_probs: np.ndarray, peaks: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The formula of the class doc: ``p (B, 1 + C)``, ``class_probs (B, C)``,
        ``peaks (B,)`` -> category probabilities ``(B, C)`` and scores ``(B,)``."""
        joint = p[:, 1:] * np.power(np.maximum(class_probs, 1e-9), self.prob_weight)
        joint /= np.maximum(joint.sum(1, keepdims=True), 1e-12)
        scores = (1.0 - p[:, 0]) * joint.max(1) * np.power(peaks, self.peak_weight)
        return joint, scores

    def rescore(self, rgb, depth, K, masks: np.ndarray, inst) -> tuple[np.ndarray, np.ndarray]:
        """Category probabilities ``(M, C)`` and scores ``(M,)`` of the candidates ``inst``
        (:class:`~cass.segmentation.postprocess.Instances`) with masks ``(M, H, W)``."""
        probs, scores = inst.class_probs.copy(), inst.scores.copy()
        rng = np.random.default_rng(self.seed)
        config = self.net.config
        seen = [mask_points(depth, rgb, K, mask) for mask in masks]
        rows = [j for j, (points, _) in enumerate(seen) if len(points) >= MIN_POINTS]
        heights = [None] * len(seen)
        if config.table and rows:
            heights = table_heights(depth, K, masks, [points for points, _ in seen])
        inputs = [
            category_input(*seen[j], config.points, rng, heights[j], config.table) for j in rows
        ]
        if rows:
            p = self.probabilities(np.stack(inputs))
            probs[rows], scores[rows] = self.combine(p, inst.class_probs[rows], inst.peaks[rows])
        return probs, scores

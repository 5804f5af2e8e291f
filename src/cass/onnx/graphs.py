"""The networks of the pipeline as ONNX graphs: each one's torch module with positional
tensor inputs and outputs, example inputs to trace it with, and its dynamic axes.

Four networks run per frame: the pose network (:meth:`cass.models.CassNet.predict_votes`,
whose votes are pooled afterwards in torch: the pooling's median and SVD have no ONNX
form), the segmenter's 2D network, its category network and the end network. The shape
fit's decoder stays in torch, which alone gives it gradients.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from cass.models.cass_net import VOTE_KEYS

__all__ = [
    "Graph",
    "POSE_OUTPUTS",
    "pose_graph",
    "segmenter_graph",
    "category_graph",
    "ends_graph",
]

POSE_OUTPUTS = ("recon", "code", *VOTE_KEYS)
SEGMENTER_OUTPUTS = ("semantic", "center", "offset")


@dataclass
class Graph:
    """One network to export.

    Attributes:
        kind: ``"pose"``, ``"segmenter"``, ``"category"`` or ``"ends"`` (its file's name).
        module: positional tensors in, a tuple of tensors out.
        inputs: ``{name: example tensor}`` in the module's argument order.
        outputs: the output names, in order.
        dynamic: ``{input or output name: {axis: axis name}}``.
    """

    kind: str
    module: nn.Module
    inputs: dict[str, Tensor]
    outputs: tuple[str, ...]
    dynamic: dict[str, dict[int, str]]


class _PoseModule(nn.Module):
    def __init__(self, net, keys: tuple[str, ...], votes: int):
        super().__init__()
        self.net, self.keys, self.votes = net, keys, votes

    def forward(self, *tensors: Tensor) -> tuple[Tensor, ...]:
        out = self.net.predict_votes(dict(zip(self.keys, tensors, strict=True)), self.votes)
        return tuple(out[k] for k in POSE_OUTPUTS)


def pose_graph(net, crop_size: int, n_points: int, votes: int) -> Graph:
    """The pose network of an :class:`~cass.inference.estimator.Estimator` (``net`` a
    :class:`~cass.models.CassNet` in eval mode), voting at ``votes`` points (0: all);
    the batch (objects) is dynamic."""
    B, S, P = 2, crop_size, n_points
    g = torch.Generator().manual_seed(0)
    inputs = {
        "rgb": torch.randn(B, 3, S, S, generator=g),
        "choose": torch.randint(0, S * S, (B, P), generator=g),
        "points": torch.randn(B, P, 3, generator=g) * 0.05 + torch.tensor([0.0, 0.0, 0.8]),
        "class_id": torch.arange(1, B + 1),
    }
    if net.cfg.border_inputs:
        inputs["border"] = torch.rand(B, P, 4, generator=g)
    names = (*inputs, *POSE_OUTPUTS)
    return Graph(
        "pose",
        _PoseModule(net, tuple(inputs), votes),
        inputs,
        POSE_OUTPUTS,
        {name: {0: "objects"} for name in names},
    )


class _DictOutputs(nn.Module):
    def __init__(self, net: nn.Module, keys: tuple[str, ...]):
        super().__init__()
        self.net, self.keys = net, keys

    def forward(self, x: Tensor) -> tuple[Tensor, ...]:
        out = self.net(x)
        return tuple(out[k] for k in self.keys)


def segmenter_graph(net, height: int, width: int) -> Graph:
    """The segmenter's :class:`~cass.segmentation.model.SegNet` (BatchNorm folded), traced
    at an input of ``height x width``; batch and size are dynamic."""
    from cass.segmentation.model import IN_CHANNELS

    x = torch.randn(1, IN_CHANNELS, height, width, generator=torch.Generator().manual_seed(0))
    image = {0: "batch", 2: "height", 3: "width"}
    heads = {0: "batch", 2: "rows", 3: "cols"}
    return Graph(
        "segmenter",
        _DictOutputs(net, SEGMENTER_OUTPUTS),
        {"input": x},
        SEGMENTER_OUTPUTS,
        {"input": image, **{k: heads for k in SEGMENTER_OUTPUTS}},
    )


def category_graph(net) -> Graph:
    """The segmenter's :class:`~cass.segmentation.category_net.CategoryNet`; the batch
    (detections) is dynamic."""
    shape = (3, net.config.points, net.config.in_channels)
    x = torch.randn(*shape, generator=torch.Generator().manual_seed(0)) * 0.1
    return Graph(
        "category",
        net,
        {"points": x},
        ("logits",),
        {"points": {0: "detections"}, "logits": {0: "detections"}},
    )


def ends_graph(net) -> Graph:
    """The :class:`~cass.ends.model.EndNet`; the batch (views) is dynamic."""
    from cass.ends.model import END_CATEGORIES

    x = torch.randn(4, net.config.points, 6, generator=torch.Generator().manual_seed(0)) * 0.1
    category = torch.arange(4) % len(END_CATEGORIES)
    return Graph(
        "ends",
        net,
        {"points": x, "category": category},
        ("logit",),
        {"points": {0: "views"}, "category": {0: "views"}, "logit": {0: "views"}},
    )

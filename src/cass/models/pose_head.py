"""The pose head: [F_vf, F_pho, F_geo] -> per-class rotation and translation offset.

Two branches of 1D convolutions with kernel 1 (on a length-1 sequence, i.e. per-instance
fully connected layers) with ReLU, one for the rotation and one for the translation, as in
DenseFusion's and the CASS release's pose heads. Each branch outputs one prediction per
class (``num_classes * 4`` or ``* 6``, and ``num_classes * 3`` channels) and the row's
class selects its own. The rotation is a unit quaternion (the paper and the release) or
the continuous 6D representation of Zhou et al. (``rotation="6d"``). The branches have no
BatchNorm: the release's (DenseFusion's) head has none, and a per-instance BatchNorm would
fail to train on a batch of one.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor, nn

from cass.errors import InputError
from cass.losses import quaternion_to_matrix, rotation_6d_to_matrix
from cass.models.batch import check_class_id
from cass.models.config import ROTATIONS

__all__ = ["PoseHead", "PoseOutput", "DensePoseHead", "DenseOutput"]

_WIDTH = {"quaternion": 4, "6d": 6}  # numbers per class of each of ROTATIONS


class PoseOutput(NamedTuple):
    """The pose head's output.

    Attributes:
        R: ``(B, 3, 3)`` object-to-camera rotations.
        offset: ``(B, 3)`` translation relative to the observed patch's centroid, metres.
    """

    R: Tensor
    offset: Tensor


class DenseOutput(NamedTuple):
    """The dense pose head's per-point votes.

    Attributes:
        R: ``(B, S, 3, 3)`` object-to-camera rotation of each vote.
        offset: ``(B, S, 3)`` translation relative to each vote's point, metres.
        confidence: ``(B, S)`` in (0, 1).
    """

    R: Tensor
    offset: Tensor
    confidence: Tensor


def _to_matrix(raw: Tensor, representation: str) -> Tensor:
    """``(..., 4)`` quaternions or ``(..., 6)`` 6D vectors -> ``(..., 3, 3)`` rotations."""
    lead = raw.shape[:-1]
    raw = raw.reshape(-1, raw.shape[-1])
    if representation == "6d":
        R = rotation_6d_to_matrix(raw)
    else:
        R = quaternion_to_matrix(raw / raw.norm(dim=1, keepdim=True).clamp_min(1e-8))
    return R.view(*lead, 3, 3)


def _branch(in_dim: int, hidden: Sequence[int], out_dim: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    c = in_dim
    for h in hidden:
        layers += [nn.Conv1d(c, h, 1), nn.ReLU(inplace=True)]
        c = h
    layers.append(nn.Conv1d(c, out_dim, 1))
    return nn.Sequential(*layers)


class PoseHead(nn.Module):
    """Per-class rotation and translation regression from a concatenated feature.

    Args:
        in_dim: F, the feature width (``ModelConfig.feature_dims``: 3N, or 2N for the
            ``no_cass`` ablation, one N more with ``geo_pool: mean+max``).
        hidden: hidden widths of each branch (release 640, 256, 128).
        num_classes: K; class ids are ``1..K``.
        rotation: ``"quaternion"`` or ``"6d"``.

    Shapes:
        ``forward(features, class_id)``: ``(B, F)``, ``(B,)`` long -> :class:`PoseOutput`
        with ``(B, 3, 3)`` and ``(B, 3)``.
    """

    def __init__(
        self, in_dim: int, hidden: Sequence[int], num_classes: int, rotation: str = "quaternion"
    ) -> None:
        super().__init__()
        if rotation not in ROTATIONS:
            raise InputError(
                f"PoseHead rotation: expected one of {list(ROTATIONS)}, got {rotation!r}"
            )
        self.in_dim = int(in_dim)
        self.num_classes = int(num_classes)
        self.representation = rotation
        self.rotation = _branch(in_dim, hidden, _WIDTH[rotation] * num_classes)
        self.translation = _branch(in_dim, hidden, 3 * num_classes)

    def forward(self, features: Tensor, class_id: Tensor) -> PoseOutput:
        """Predict each row's pose for its class.

        Args:
            features: ``(B, F)`` concatenated [F_vf, F_pho, F_geo].
            class_id: ``(B,)`` long class ids in ``1..num_classes``.

        Returns:
            :class:`PoseOutput`: rotation ``(B, 3, 3)`` and offset ``(B, 3)``.
        """
        B = features.shape[0]
        if features.ndim != 2 or features.shape[1] != self.in_dim:
            raise InputError(
                f"PoseHead: expected features of shape (B, {self.in_dim}), got "
                f"{tuple(features.shape)}"
            )
        check_class_id(class_id, B, self.num_classes)
        x = features.unsqueeze(2)  # (B, F, 1)
        rows = torch.arange(B, device=features.device)
        k = class_id - 1
        raw = self.rotation(x).view(B, self.num_classes, -1)[rows, k]
        offset = self.translation(x).view(B, self.num_classes, 3)[rows, k]
        return PoseOutput(_to_matrix(raw, self.representation), offset)


class DensePoseHead(nn.Module):
    """DenseFusion-style per-point votes: a rotation, an offset and a confidence per point.

    Each point's input is its own per-point feature, the instance's global feature, with
    ``pixel_dim > 0`` the colour feature of the point's pixel and with ``border_dim > 0``
    its image-edge features, concatenated in this order (new inputs go last, so a head
    trained without them widens with zero weights and predicts the same); three branches
    of 1x1 convolutions (as :class:`PoseHead`'s) give one prediction per class and the
    row's class selects its own.

    The forward computes only what that needs (the same values, up to float rounding, as
    running each branch on the concatenation): each branch's first layer splits into
    ``W_point [point, pixel, border] + W_global features + b``, and the global part is
    computed once per row ``(B, H)`` and broadcast over the S points rather than once per
    point (the global features are 768 of the 1088 inputs of the bundled model's votes);
    the last layer computes only the rows of the row's class. The parameters and their
    names are those of the plain branches, so checkpoints load as before.

    Args:
        in_dim: F, the global feature width (``ModelConfig.feature_dims``).
        point_dim: C, the per-point feature width.
        hidden: hidden widths of each branch (at least one).
        num_classes: K; class ids are ``1..K``.
        rotation: ``"quaternion"`` or ``"6d"``.
        pixel_dim: D, the per-pixel colour feature width (0: none).
        border_dim: E, the per-point image-edge feature width (0: none).

    Shapes:
        ``forward(features, point_features, class_id, pixel_features, border_features)``:
        ``(B, F)``, ``(B, C, S)``, ``(B,)`` long, ``(B, D, S)`` or ``None``, ``(B, E, S)``
        or ``None`` -> :class:`DenseOutput` with ``(B, S, 3, 3)``, ``(B, S, 3)``, ``(B, S)``.
    """

    def __init__(
        self,
        in_dim: int,
        point_dim: int,
        hidden: Sequence[int],
        num_classes: int,
        rotation: str = "quaternion",
        pixel_dim: int = 0,
        border_dim: int = 0,
    ) -> None:
        super().__init__()
        if rotation not in ROTATIONS:
            raise InputError(
                f"DensePoseHead rotation: expected one of {list(ROTATIONS)}, got {rotation!r}"
            )
        if not hidden:
            raise InputError("DensePoseHead hidden: expected at least one hidden width, got none")
        self.in_dim, self.point_dim, self.pixel_dim = int(in_dim), int(point_dim), int(pixel_dim)
        self.border_dim = int(border_dim)
        self.num_classes = int(num_classes)
        self.representation = rotation
        width = self.in_dim + self.point_dim + self.pixel_dim + self.border_dim
        self.rotation = _branch(width, hidden, _WIDTH[rotation] * num_classes)
        self.translation = _branch(width, hidden, 3 * num_classes)
        self.confidence = _branch(width, hidden, num_classes)

    def forward(
        self,
        features: Tensor,
        point_features: Tensor,
        class_id: Tensor,
        pixel_features: Tensor | None = None,
        border_features: Tensor | None = None,
    ) -> DenseOutput:
        """Every point's vote for its row's class.

        Args:
            features: ``(B, F)`` global [F_vf, F_pho, F_geo].
            point_features: ``(B, C, S)`` per-point features of S observed points.
            class_id: ``(B,)`` long class ids in ``1..num_classes``.
            pixel_features: ``(B, D, S)`` the colour features of the points' pixels;
                required when ``pixel_dim > 0``, refused otherwise.
            border_features: ``(B, E, S)`` the points' image-edge features; required when
                ``border_dim > 0``, refused otherwise.

        Returns:
            :class:`DenseOutput`.
        """
        B = features.shape[0]
        if features.ndim != 2 or features.shape[1] != self.in_dim:
            raise InputError(
                f"DensePoseHead: expected features of shape (B, {self.in_dim}), got "
                f"{tuple(features.shape)}"
            )
        if (
            point_features.ndim != 3
            or point_features.shape[:2] != (B, self.point_dim)
            or point_features.shape[2] == 0
        ):
            raise InputError(
                f"DensePoseHead: expected point features of shape ({B}, {self.point_dim}, S), "
                f"S > 0, got {tuple(point_features.shape)}"
            )
        check_class_id(class_id, B, self.num_classes)
        S = point_features.shape[2]
        parts = [point_features]  # the per-point inputs, without the global features
        for name, width, extra in (
            ("pixel", self.pixel_dim, pixel_features),
            ("border", self.border_dim, border_features),
        ):
            if not width and extra is None:
                continue
            if extra is None or tuple(extra.shape) != (B, width, S):
                got = None if extra is None else tuple(extra.shape)
                raise InputError(
                    f"DensePoseHead: expected {name} features of shape ({B}, {width}, {S}) "
                    f"({name}_dim {width}), got {got}"
                )
            parts.append(extra)
        x = parts[0] if len(parts) == 1 else torch.cat(parts, dim=1)
        k = class_id - 1

        def per_class(branch: nn.Sequential) -> Tensor:  # (B, S, width)
            h = branch[1:-1](_first_layer(branch[0], x, features, self.point_dim))
            return _class_rows(branch[-1], h, k, self.num_classes)

        R = _to_matrix(per_class(self.rotation), self.representation)
        offset = per_class(self.translation)
        confidence = torch.sigmoid(per_class(self.confidence).squeeze(2))
        return DenseOutput(R, offset, confidence)


def _first_layer(conv: nn.Conv1d, points: Tensor, features: Tensor, point_dim: int) -> Tensor:
    """A dense branch's first 1x1 convolution on ``[point, features, rest]`` per point,
    with the global ``features``' term computed once per row.

    Args:
        conv: the layer, ``C + F + R`` input channels in that order, H outputs.
        points: ``(B, C + R, S)`` the per-point inputs (point features, then the rest).
        features: ``(B, F)`` the global features, the same for every point of a row.
        point_dim: C.

    Returns:
        ``(B, H, S)``, before the ReLU.
    """
    W = conv.weight[:, :, 0]  # (H, C + F + R)
    C, F = point_dim, features.shape[1]
    W_point = torch.cat([W[:, :C], W[:, C + F :]], dim=1)  # (H, C + R)
    shift = torch.addmm(conv.bias, features, W[:, C : C + F].T)  # (B, H)
    return torch.baddbmm(shift.unsqueeze(2), W_point.expand(points.shape[0], -1, -1), points)


def _class_rows(conv: nn.Conv1d, h: Tensor, k: Tensor, num_classes: int) -> Tensor:
    """A branch's last 1x1 convolution, only the output rows of each row's class.

    Args:
        conv: the layer, ``K * w`` outputs (class-major) from H inputs.
        h: ``(B, H, S)`` its input.
        k: ``(B,)`` long class indices in ``0..K-1``.
        num_classes: K.

    Returns:
        ``(B, S, w)`` the class's w outputs at each point.
    """
    W = conv.weight.view(num_classes, -1, conv.in_channels)[k]  # (B, w, H)
    b = conv.bias.view(num_classes, -1)[k]  # (B, w)
    return torch.baddbmm(b.unsqueeze(1), h.transpose(1, 2), W.transpose(1, 2))

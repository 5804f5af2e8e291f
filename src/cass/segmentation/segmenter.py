"""The built-in instance segmenter: category, mask and score of every object in an RGB-D frame.

Example:
    >>> seg = BuiltinSegmenter.from_checkpoint("runs/segmenter/segmenter.pt")
    >>> dets = seg(rgb, depth)          # list of Detection, by descending score
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from cass.categories import NAMES
from cass.errors import InputError
from cass.inference.records import Detection
from cass.segmentation.category_net import CategoryRescorer
from cass.segmentation.export import read_segmenter
from cass.segmentation.inputs import (
    InputConfig,
    check_frame,
    input_size_for,
    normalize_input,
    resize_frame,
)
from cass.segmentation.model import NetConfig, SegNet, fuse_batchnorm
from cass.segmentation.postprocess import PostConfig, full_size_masks, group_instances

__all__ = ["BuiltinSegmenter", "DEFAULT_SCORE_THRESHOLD"]

DEFAULT_SCORE_THRESHOLD = 0.3


class BuiltinSegmenter:
    """A trained :class:`~cass.segmentation.model.SegNet` with its pre- and post-processing.

    Args:
        net: the network (put in eval mode).
        input_cfg: the input resolution and normalisation it was trained with.
        post: post-processing thresholds.
        score_threshold: detections scoring below it are dropped.
        device: where the network runs.
        category: the category network that names and scores each detection from its
            depth points (:class:`~cass.segmentation.category_net.CategoryRescorer`), or
            None for the 2D network's classes and scores.
    """

    takes_intrinsics = True  # Estimator.predict passes K to it

    def __init__(
        self,
        net: SegNet,
        input_cfg: InputConfig,
        post: PostConfig | None = None,
        score_threshold: float = DEFAULT_SCORE_THRESHOLD,
        device: str | torch.device = "cpu",
        category: CategoryRescorer | None = None,
    ):
        if not 0.0 <= score_threshold <= 1.0:
            raise InputError(f"score_threshold={score_threshold}: expected a value in [0, 1]")
        self.device = torch.device(device)
        self.net = net.to(self.device).eval()
        self.forward = self.net  # cass.onnx.use_onnx swaps in its graph
        self.backend = "torch"
        self.source = "<in memory>"
        self.input_cfg = input_cfg
        self.post = post or PostConfig()
        self.score_threshold = float(score_threshold)
        self.category = category.to(self.device) if category is not None else None

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        device: str | torch.device = "cpu",
        score_threshold: float | None = None,
        backend: str = "torch",
        onnx_dir: str | Path | None = None,
    ) -> BuiltinSegmenter:
        """Load ``segmenter.pt`` (or a ``cass train-segmenter`` checkpoint); BatchNorm is
        folded into the convolutions (:func:`~cass.segmentation.model.fuse_batchnorm`).
        ``backend="onnx"`` runs its networks with onnxruntime (:func:`cass.onnx.use_onnx`;
        the graphs of ``onnx_dir``, a folder of ``cass export --format onnx``, or
        exported to a cache on first use).

        Raises:
            InputError: the file is missing, damaged or not a segmenter, or its class ids are
                not the NOCS ids of :data:`cass.categories.NAMES` (named in the message).
        """
        data = read_segmenter(path)
        try:
            net = SegNet(NetConfig.from_dict(data["net"]))
            net.load_state_dict(data["model"])
            fuse_batchnorm(net)
            input_cfg = InputConfig.from_dict(data["input"])
            post = PostConfig.from_dict(data["post"])
            category = CategoryRescorer.from_dict(data["category"]) if "category" in data else None
        except (RuntimeError, TypeError, KeyError, InputError) as exc:
            raise InputError(
                f"segmenter checkpoint {path}: inconsistent contents ({exc})"
            ) from None
        cats, n = list(data["categories"]), net.cfg.num_classes
        if cats != list(NAMES[: len(cats)]) or len(cats) != n:  # ids would mislabel objects
            raise InputError(
                f"segmenter checkpoint {path}: its class ids 1..{n} stand for {cats}, but cass's "
                f"class ids 1..{len(NAMES)} are {list(NAMES)}; expected the first {n} of those"
            )
        if score_threshold is None:
            score_threshold = float(data.get("score_threshold", DEFAULT_SCORE_THRESHOLD))
        seg = cls(net, input_cfg, post, score_threshold, device, category)
        seg.source = str(path)
        from cass.onnx import apply_backend

        apply_backend(backend, onnx_dir, segmenter=seg)
        return seg

    @torch.inference_mode()
    def heads(self, rgb: np.ndarray, depth: np.ndarray) -> dict[str, torch.Tensor]:
        """The network's raw outputs for one frame (``(C', h, w)`` CPU tensors, module
        :mod:`cass.segmentation.model`)."""
        rgb, depth = check_frame(rgb, depth)
        size = input_size_for(*rgb.shape[:2], self.input_cfg)
        small_rgb, small_depth = resize_frame(rgb, depth, size, self.input_cfg.min_valid)
        x = torch.from_numpy(normalize_input(small_rgb, small_depth, self.input_cfg))
        out = self.forward(x[None].to(self.device))
        return {k: v[0].float().cpu() for k, v in out.items()}

    def _instances(self, rgb: np.ndarray, depth: np.ndarray):
        out = self.heads(rgb, depth)
        return group_instances(out["semantic"], out["center"][0], out["offset"], self.post)

    def candidates(self, rgb: np.ndarray, depth: np.ndarray):
        """Every instance the 2D network finds, whatever its score.

        Returns:
            :class:`~cass.segmentation.postprocess.Instances` (by descending 2D score) and
            their ``(M, H, W)`` bool masks at the frame's size.
        """
        inst = self._instances(rgb, depth)
        return inst, full_size_masks(inst, np.asarray(rgb).shape[:2])

    def __call__(
        self,
        rgb: np.ndarray,
        depth: np.ndarray,
        score_threshold: float | None = None,
        *,
        K: np.ndarray | None = None,
    ) -> list[Detection]:
        """Segment one frame.

        Args:
            rgb: ``(H, W, 3)`` uint8 RGB.
            depth: ``(H, W)`` float metres, 0 = missing.
            score_threshold: overrides :attr:`score_threshold` for this call.
            K: ``(3, 3)`` intrinsics; with them, the category network (when the checkpoint
                has one) names and scores each detection from its depth points.

        Returns:
            :class:`~cass.inference.records.Detection` list (``mask (H, W)`` bool, disjoint,
            ``class_scores (C,)``), by descending score.
        """
        thr = self.score_threshold if score_threshold is None else float(score_threshold)
        size = np.asarray(rgb).shape[:2]
        inst = self._instances(rgb, depth)
        masks = None
        if self.category is not None and K is not None and len(inst.keep):
            # every candidate's mask gives its depth points; a candidate the category
            # network drops keeps its pixels out of its neighbours' masks
            masks = full_size_masks(inst, size)
            inst.class_probs, inst.scores = self.category.rescore(rgb, depth, K, masks, inst)
            inst.class_ids = np.argmax(inst.class_probs, 1) + 1
        order = np.argsort(-inst.scores, kind="stable")
        rows = order[inst.scores[order] >= thr]
        inst.select(rows)
        masks = full_size_masks(inst, size) if masks is None else masks[rows]
        return [
            Detection(int(c), float(s), m, class_scores=p.astype(np.float32))
            for c, s, m, p in zip(inst.class_ids, inst.scores, masks, inst.class_probs, strict=True)
            if m.any()
        ]

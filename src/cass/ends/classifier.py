"""Inference with a trained end network: should a lying object's estimate be turned over?

``ends.pt`` (what ``cass train-ends`` writes, and the bundled one,
:func:`cass.pretrained.ends_path`) is a cass checkpoint of kind :data:`KIND` holding the
network's weights, its :class:`~cass.ends.model.EndNetConfig`, the categories, the git
commit and the iterations trained. :class:`EndClassifier` loads one;
:meth:`EndClassifier.turn_logit` scores an estimate.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from cass.categories import by_name, is_symmetric
from cass.ends.model import END_CATEGORIES, EndNet, EndNetConfig, end_input
from cass.errors import InputError
from cass.geometry.rotations import rotation_about_y

__all__ = ["EndClassifier", "KIND", "VIEWS"]

KIND = "ends"  # the ``kind`` entry of an ``ends.pt``
# views averaged per estimate: for bottles and cans turns of the frame about y (which they
# are symmetric about), for mugs other point subsets; 8 get more ends right than 1
# (measured: docs/results.md, Design choices)
VIEWS = 8


class EndClassifier:
    """A trained :class:`~cass.ends.model.EndNet` (eval mode) and its config.

    Args:
        net: the network. device: where to run it.
        source: where it came from, for messages.
    """

    def __init__(self, net: EndNet, device="cpu", source: str = "<in memory>"):
        self.device = torch.device(device)
        self.net = net.to(self.device).eval()
        self.forward = self.net  # cass.onnx.use_onnx swaps in its graph
        self.config: EndNetConfig = net.config
        self.source = source

    @classmethod
    def from_file(cls, path: str | Path | None = None, device="cpu") -> EndClassifier:
        """Load an ``ends.pt`` (default: the bundled one); a missing, damaged or foreign
        file raises InputError naming it."""
        from cass.training.checkpoint import load_checkpoint

        if path is None:
            from cass.pretrained import ends_path

            path = ends_path()
        data = load_checkpoint(path)
        if data.get("kind") != KIND:
            raise InputError(
                f"end network {path}: not an ends.pt (kind {data.get('kind')!r}, expected "
                f"{KIND!r}); make one with cass train-ends"
            )
        if tuple(data.get("categories", ())) != END_CATEGORIES:
            raise InputError(
                f"end network {path}: made for categories {data.get('categories')}, this "
                f"version of cass asks {list(END_CATEGORIES)}"
            )
        try:
            net = EndNet(EndNetConfig(**data["net"]))
            net.load_state_dict(data["model"])
        except (KeyError, TypeError, RuntimeError) as exc:
            raise InputError(f"end network {path}: weights do not fit its config ({exc})") from None
        return cls(net, device, str(path))

    @torch.no_grad()
    def turn_logit(
        self,
        category: str,
        points: np.ndarray,
        colors: np.ndarray,
        R: np.ndarray,
        t: np.ndarray,
        size: np.ndarray,
        seed: int = 0,
    ) -> float:
        """The mean logit over :data:`VIEWS` views that the estimate ``(R, t, size)`` of an
        object lies on its wrong end (> 0: turn it, ``R @ LOOK_ALIKE``).

        Args:
            category: one of :data:`~cass.ends.model.END_CATEGORIES`.
            points: ``(N, 3)`` its observed points, camera frame, N >= 1.
            colors: ``(N, 3)`` uint8 RGB of their pixels.
            R: ``(3, 3)``. t: ``(3,)`` box centre. size: ``(3,)`` extents, metres.
            seed: seeds the point subsets.
        """
        if category not in END_CATEGORIES:
            raise InputError(f"end network: category {category!r} is not one of {END_CATEGORIES}")
        if len(points) == 0:
            raise InputError("end network: no observed points")
        rng = np.random.default_rng(seed)
        n = self.config.points
        R = np.asarray(R, np.float64)
        if is_symmetric(by_name(category).id):
            frames = R @ rotation_about_y(2 * np.pi * np.arange(VIEWS) / VIEWS)
        else:
            frames = np.repeat(R[None], VIEWS, axis=0)
        views = []
        for R_view in frames:
            pick = rng.choice(len(points), n, replace=len(points) < n)
            views.append(end_input(points[pick], colors[pick], R_view, t, size))
        x = torch.from_numpy(np.stack(views)).to(self.device)
        c = torch.full((VIEWS,), END_CATEGORIES.index(category), device=self.device)
        return float(self.forward(x, c).mean())

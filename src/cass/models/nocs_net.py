"""The NOCS-map baseline (Wang et al., CVPR 2019) in the CASS framework.

NOCS predicts, for each pixel of a detected object, its Normalized Object Coordinates: the
point's place in the category's canonical frame, scaled so that the object's tight box
has a diagonal of 1 (``cass`` keeps them centred, in ``[-0.5, 0.5]``; NOCS.md). The pose
and size follow without a network: a RANSAC Umeyama fit of the predicted coordinates to
the back-projected depth gives the similarity ``p = s R x + t`` (rotation, translation and
the diagonal ``s``), and the size is ``2 max |x|`` per axis, times ``s``.

Here, as in NOCS, the coordinates come from the colour crop alone: a
:class:`~cass.models.photometric.PhotometricCNN` (the U-Net of our RGB-D encoders, in place
of Mask R-CNN's coordinate head) gives each chosen pixel a feature, and per-point 1x1
convolutions regress one coordinate triple per class (NOCS's class-specific maps), of
which the object's class is read. Training regresses the coordinates of each observed
point under its ground-truth pose with NOCS's soft L1 loss, for symmetric rows the least
loss over ``nocs_symmetry_steps`` turns of the target about ``y``
(:func:`cass.losses.nocs_map_loss`). It trains through the same three-stage loop as CASS
(:class:`NocsNet` trains every module in every stage) on the same instances.

::

    rgb (B,3,S,S), choose (B,P) --PhotometricCNN--> (B,C,P) --1x1 convs--> x (B,P,3)
    x, points (B,P,3) --RANSAC Umeyama--> s, R, t;  size = 2 s max|x|
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

from cass.errors import InputError
from cass.geometry.alignment import ransac_umeyama
from cass.losses import nocs_map_loss, nocs_targets
from cass.models.batch import KEYS_PREDICT, KEYS_STAGE, check_batch, check_class_id, check_stage
from cass.models.config import ModelConfig
from cass.models.photometric import PhotometricCNN

__all__ = ["NocsNet", "fit_nocs_pose"]


class NocsNet(nn.Module):
    """Per-point NOCS coordinates from the colour crop; pose and size by RANSAC Umeyama.

    Submodules: ``cnn`` (:class:`PhotometricCNN`, ``pose_pho_channels`` per pixel, widths
    ``cnn_dims``) and ``head`` (1x1 convolutions through ``pose_hidden`` to ``3 *
    num_classes``).

    Args:
        cfg: a :class:`ModelConfig` with ``method: nocs``.

    :meth:`forward` takes the batches of stages 2 and 3 (:mod:`cass.models.batch`, plus
    ``size``); :meth:`predict` those of :meth:`cass.models.CassNet.predict`.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        if not isinstance(cfg, ModelConfig) or cfg.method != "nocs":
            raise InputError("NocsNet: expected a ModelConfig with method 'nocs'")
        self.cfg = cfg
        self.cnn = PhotometricCNN(cfg.pose_pho_channels, cfg.cnn_dims)
        layers: list[nn.Module] = []
        c = cfg.pose_pho_channels
        for w in cfg.pose_hidden:
            layers += [nn.Conv1d(c, w, 1), nn.ReLU(inplace=True)]
            c = w
        layers.append(nn.Conv1d(c, 3 * cfg.num_classes, 1))
        self.head = nn.Sequential(*layers)
        nn.init.zeros_(self.head[-1].weight)  # every coordinate starts at the centre
        nn.init.zeros_(self.head[-1].bias)
        self._stage: int | None = None

    # the stage interface of CassNet: one network, trained whole in every stage
    @property
    def stage(self) -> int | None:
        return self._stage

    def stage_modules(self, stage: int) -> list[nn.Module]:
        """Every module, in every stage (1, 2 or 3)."""
        check_stage(stage)
        return [self.cnn, self.head]

    def set_stage(self, stage: int) -> None:
        """Train ``stage`` (everything trains in every stage)."""
        check_stage(stage)
        self._stage = stage
        for p in self.parameters():
            p.requires_grad_(True)
        self.train()

    def coordinates(self, batch: dict[str, Tensor]) -> Tensor:
        """``(B, P, 3)`` predicted NOCS coordinates of the observed points, for their class.

        Args:
            batch: ``rgb (B,3,S,S)``, ``choose (B,P)``, ``class_id (B,)`` (1..num_classes).
        """
        check_class_id(batch["class_id"], len(batch["rgb"]), self.cfg.num_classes)
        cid = batch["class_id"]
        pixels = self.cnn.at_pixels(batch["rgb"], batch["choose"])  # (B, C, P)
        maps = self.head(pixels)  # (B, 3 * K, P)
        B, _, P = maps.shape
        maps = maps.reshape(B, self.cfg.num_classes, 3, P)
        own = maps[torch.arange(B, device=maps.device), cid - 1]  # (B, 3, P)
        return own.transpose(1, 2)

    def forward(self, batch: dict[str, Tensor], stage: int) -> dict[str, Tensor]:
        """Training forward: ``loss`` = ``nocs``, the soft L1 coordinate loss (NOCS units).

        Args:
            batch: the keys of ``KEYS_STAGE[2]`` and ``size (B, 3)`` (a stage-1 batch
                must hold its RGB-D half; shapes are ignored).
            stage: 1, 2 or 3; must match :meth:`set_stage` if that was called.

        Returns:
            ``"loss"`` and ``"nocs"`` (detached).
        """
        check_stage(stage)
        if self._stage is not None and stage != self._stage:
            raise InputError(f"forward(stage={stage}) but set_stage({self._stage}) is in effect")
        check_batch(batch, (*KEYS_STAGE[2], "size"))
        target = nocs_targets(batch["points"], batch["R"], batch["t"], batch["size"])
        pred = self.coordinates(batch)
        loss = nocs_map_loss(pred, target, batch["symmetric"], self.cfg.nocs_symmetry_steps).mean()
        return {"loss": loss, "nocs": loss.detach()}

    @torch.no_grad()
    def predict(self, batch: dict[str, Tensor], seed: int = 0) -> dict[str, Tensor]:
        """Inference: coordinates, then one RANSAC Umeyama fit per instance (numpy).

        Args:
            batch: ``rgb``, ``choose``, ``points (B,P,3)`` (camera frame, metres),
                ``class_id``.
            seed: seeds RANSAC (results are deterministic).

        Returns:
            ``"R" (B,3,3)``, ``"t" (B,3)`` the box centre (the NOCS origin), ``"size"
            (B,3)`` metres, ``"recon" (B,P,3)`` the predicted coordinates in metres
            (``s x``: the observed part of the object in its own frame), ``"code" (B,0)``
            (no shape code), ``"confidence" (B,)`` the fit's inlier share, and
            ``"box_centred" (B,)`` true: ``t`` and ``size`` are the box (NOCS's box is
            centred on the NOCS origin), not the box of ``recon``.
        """
        check_batch(batch, KEYS_PREDICT)
        coords = self.coordinates(batch)
        x = coords.double().cpu().numpy()
        pts = batch["points"].double().cpu().numpy()
        iters = self.cfg.nocs_ransac_iterations
        # each object draws from its own generator (seeded by its place in the batch), not
        # from what the objects before it left of a shared one
        fits = [
            fit_nocs_pose(x[b], pts[b], np.random.default_rng([seed, b]), iters)
            for b in range(len(x))
        ]
        dev, dt = coords.device, coords.dtype

        def stack(i: int) -> Tensor:
            return torch.as_tensor(np.stack([f[i] for f in fits]), dtype=dt, device=dev)

        R, t, size, recon, conf = (stack(i) for i in range(5))
        B = len(x)
        return {
            "R": R,
            "t": t,
            "size": size,
            "recon": recon,
            "code": coords.new_zeros(B, 0),
            "confidence": conf,
            "box_centred": torch.ones(B, dtype=torch.bool, device=dev),
        }


def fit_nocs_pose(
    coords: np.ndarray, points: np.ndarray, rng: np.random.Generator, iterations: int = 128
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Pose and size from NOCS coordinates and their depth points, as NOCS computes them.

    Args:
        coords: ``(P, 3)`` NOCS coordinates (centred, box diagonal 1).
        points: ``(P, 3)`` the same points in the camera frame, metres.
        rng: seeds RANSAC.
        iterations: RANSAC hypotheses (:func:`~cass.geometry.alignment.ransac_umeyama`).

    Returns:
        ``R (3,3)``, ``t (3,)`` (the NOCS origin in the camera), ``size (3,)`` = ``2 s
        max|x|`` per axis over the inliers, ``recon (P,3)`` = ``s x``, and the inlier share.
        Coordinates on a line or a point (an untrained network's) fix no pose: then the
        identity, the points' mean, and the observed points about it as the
        reconstruction and its box (so the steps after the network still get a cloud), with
        a share of 0.
    """
    P = len(coords)
    if P < 3 or np.linalg.matrix_rank(coords - coords.mean(0), tol=1e-6) < 2:
        centre = points.mean(0)
        local = points - centre
        return np.eye(3), centre, 2.0 * np.abs(local).max(0), local, 0.0
    fit = ransac_umeyama(coords, points, rng, iterations=iterations)
    s = abs(fit.scale)
    inl = fit.inliers if fit.inliers.sum() >= 3 else np.ones(P, bool)
    size = 2.0 * s * np.abs(coords[inl]).max(0)
    return fit.R, fit.t, size, s * coords, float(fit.inliers.mean())

"""The assembled CASS network: shape VAE, RGB-D encoder, shared decoder, pose branch.

Data flow (paper sections 3.1-3.3)::

    shapes (B3,M,3) --PointNet(shared)--heads--> z_3d --+
                                                       +--FoldingDecoder--> recon (.,M,3)
    rgb, choose, points --RGBDEncoder-----------> z_vf --+
    rgb, choose --PhotometricFeature--> F_pho                     (separate CNN)
    points - centroid --PointNet(shared, or separate: no_dm), geo_pool--> F_geo
    [F_vf, F_pho, F_geo] --PoseHead--> R, offset;  t = centroid + offset
    or (pose_head: dense) [F_geo per point, F_vf, F_pho, F_geo (, colour per point with
        dense_pixels)] --DensePoseHead--> a vote (R, offset, confidence) per point;
        t = point + offset; pooled into one pose (votes.pool_votes, model.vote_radius)

Training runs in three stages (paper 3.4): 1 trains the VAE, decoder and RGB-D encoder on
L_CASS; 2 freezes them and trains F_pho's CNN and the pose head on L_pose; 3 fine-tunes
everything on L_CASS + pose_weight * L_pose. :meth:`CassNet.set_stage` freezes and
unfreezes; :meth:`CassNet.forward` returns the stage's losses; :meth:`CassNet.predict`
is inference (the 3D encoder is not used).
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import NamedTuple

import torch
from torch import Tensor, nn

from cass.categories import by_name
from cass.errors import InputError
from cass.losses import (
    box_extent_loss,
    chamfer_distance,
    pose_loss,
    rotation_loss,
    view_canonical_flip,
)
from cass.models.batch import (
    KEYS_PREDICT,
    KEYS_SHAPES,
    KEYS_STAGE,
    check_batch,
    check_stage,
)
from cass.models.config import ModelConfig
from cass.models.folding import FoldingDecoder
from cass.models.photometric import PhotometricFeature
from cass.models.pointnet import PointNetEncoder, pool_points
from cass.models.pose_head import DenseOutput, DensePoseHead, PoseHead
from cass.models.rgbd_encoder import RGBDEncoder
from cass.models.vae import Latent, ShapeVAE
from cass.models.votes import pool_votes

__all__ = ["CassNet", "VOTE_KEYS", "count_parameters", "pool_prediction"]


class _Pose(NamedTuple):
    R: Tensor  # (B, 3, 3)
    t: Tensor  # (B, 3)
    votes: DenseOutput | None = None  # dense head: R (B,S,3,3), t (B,S,3), confidence (B,S)


# border_inputs: each vote's own 4 image-edge features, then the object's maximum of each
BORDER_DIM = 8

# model points (a random subset) in each dense vote's L_pose: ADD-S compares B * S * M^2
# pairs, 16 * 64 * 500^2 = 256M at the cpu preset's batch with all M = 500
_DENSE_LOSS_POINTS = 100


class CassNet(nn.Module):
    """CASS: canonical shape space, view-factorising RGB-D embedding, pose and size.

    Submodules (the units that :meth:`stage_modules` freezes and unfreezes):

    - ``vae``: :class:`ShapeVAE`, the 3D encoder; ``vae.encoder`` is the PointNet shared
      with F_geo (Siamese).
    - ``decoder``: :class:`FoldingDecoder`, shared by both encoders.
    - ``rgbd_encoder``: :class:`RGBDEncoder`, giving the CASS code F_vf.
    - ``pho_feature``: :class:`PhotometricFeature`, F_pho (its own CNN).
    - ``geo_encoder``: a separate :class:`PointNetEncoder` for F_geo, only with ``no_dm``
      (otherwise ``None`` and F_geo uses ``vae.encoder``).
    - ``pose_head``: :class:`PoseHead`, or :class:`DensePoseHead` with ``pose_head:
      dense``.

    Args:
        cfg: the :class:`ModelConfig`.

    Batches are dicts of tensors, see :mod:`cass.models.batch`.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        if not isinstance(cfg, ModelConfig):
            raise InputError(f"CassNet: expected a ModelConfig, got {type(cfg).__name__}")
        self.cfg = cfg
        n = cfg.latent_dim
        shared = PointNetEncoder(cfg.pointnet_dims, n, cfg.pool)
        self.vae = ShapeVAE(shared, n, not cfg.no_vae, cfg.logvar_init)
        self.decoder = FoldingDecoder(
            n, cfg.n_points, cfg.decoder_hidden, cfg.template, cfg.template_axes
        )
        self.rgbd_encoder = RGBDEncoder(
            n,
            cfg.pho_channels,
            cfg.cnn_dims,
            cfg.pointnet_dims,
            cfg.rgbd_pooling,
            # no_bm: the RGB-D encoder regresses a 3D code, no sampling (and no idle head)
            variational=not (cfg.no_vae or cfg.no_bm),
            logvar_init=cfg.logvar_init,
        )
        self.pho_feature = PhotometricFeature(
            n, cfg.pose_pho_channels, cfg.cnn_dims, cfg.pho_project
        )
        # class ids whose targets flip_canonical turns (not saved: the config says them)
        flip_ids = [by_name(name).id for name in cfg.flip_category_names]
        self.register_buffer("flip_ids", torch.tensor(flip_ids, dtype=torch.long), persistent=False)
        self.geo_encoder = PointNetEncoder(cfg.pointnet_dims, n, cfg.pool) if cfg.no_dm else None
        if cfg.pose_head == "dense":
            pixel_dim = cfg.pose_pho_channels if cfg.dense_pixels else 0
            self.pose_head = DensePoseHead(
                cfg.feature_dims,
                n,
                cfg.pose_hidden,
                cfg.num_classes,
                cfg.rotation,
                pixel_dim,
                BORDER_DIM if cfg.border_inputs else 0,
            )
        else:
            self.pose_head = PoseHead(
                cfg.feature_dims, cfg.pose_hidden, cfg.num_classes, cfg.rotation
            )
        self._stage: int | None = None

    # ------------------------------------------------------------------ stages

    @property
    def stage(self) -> int | None:
        """The stage set by :meth:`set_stage`, or ``None`` (nothing frozen)."""
        return self._stage

    @property
    def geometry_encoder(self) -> PointNetEncoder:
        """The PointNet giving F_geo: ``vae.encoder`` (shared), or ``geo_encoder`` (no_dm)."""
        return self.geo_encoder if self.geo_encoder is not None else self.vae.encoder

    def stage_modules(self, stage: int) -> list[nn.Module]:
        """The submodules trained in a stage.

        Args:
            stage: 1 (``vae``, ``decoder``, ``rgbd_encoder``), 2 (``pho_feature``,
                ``pose_head``, and ``geo_encoder`` with ``no_dm``; the shared PointNet stays
                frozen with the VAE) or 3 (all).

        Returns:
            The modules, each a direct child of this network.
        """
        check_stage(stage)
        one = [self.vae, self.decoder, self.rgbd_encoder]
        two: list[nn.Module] = [self.pho_feature, self.pose_head]
        if self.geo_encoder is not None:
            two.append(self.geo_encoder)
        return {1: one, 2: two, 3: one + two}[stage]

    def set_stage(self, stage: int) -> None:
        """Switch to training ``stage``: its modules train, everything else is frozen.

        The parameters of :meth:`stage_modules` get ``requires_grad = True`` and the modules
        training mode; all other parameters get ``requires_grad = False`` (an optimiser
        built from ``[p for p in model.parameters() if p.requires_grad]`` sees only the
        stage's) and their modules eval mode, so that frozen BatchNorm running statistics
        do not drift and the frozen VAE heads return their mean rather than a sample.
        This holds across later ``model.train()`` calls (:meth:`train` keeps frozen
        modules in eval mode); ``model.eval()`` puts everything in eval mode, and a later
        ``set_stage`` or ``train()`` returns to training (e.g. after validation).

        Args:
            stage: 1, 2 or 3.
        """
        check_stage(stage)
        self._stage = stage
        trainable = {id(p) for m in self.stage_modules(stage) for p in m.parameters()}
        for p in self.parameters():
            p.requires_grad_(id(p) in trainable)
        self.train()

    def appended_inputs(self, old: ModelConfig) -> list[str]:
        """Layer weights that take new trailing inputs against a network built from ``old``.

        Only the switches whose new inputs come *after* the old ones qualify, so a warm
        start can keep the old columns and zero the rest
        (:func:`cass.training.checkpoint.init_from_checkpoint`): ``dense_pixels`` turned on
        (the pixel features go last in each vote), ``border_inputs`` turned on (the edge
        features go after them) and a mean-pooled RGB-D encoder turned ``mean+max`` (the
        max goes after the mean). Any other width change (``no_cass``,
        ``geo_pool``, CNN widths) moves or reorders inputs, and those layers start afresh.

        Returns:
            State-dict names of the weights (dim 1 = input channels).
        """
        cfg, names = self.cfg, []
        # the old head's inputs must be a prefix of the new one's: the same point and global
        # widths, pixels added only where the old head had no border inputs, and border
        # inputs added after pixels of the old width
        same_pixels = cfg.dense_pixels == old.dense_pixels and (
            not cfg.dense_pixels or cfg.pose_pho_channels == old.pose_pho_channels
        )
        widened = (cfg.dense_pixels and not old.dense_pixels and not old.border_inputs) or (
            cfg.border_inputs and not old.border_inputs and same_pixels
        )
        same_prefix = old.feature_dims == cfg.feature_dims and old.latent_dim == cfg.latent_dim
        if widened and old.pose_head == "dense" and same_prefix:
            names += [f"pose_head.{b}.0.weight" for b in ("confidence", "rotation", "translation")]
        if cfg.rgbd_pooling == "mean+max" and old.rgbd_pooling == "mean":
            names += ["rgbd_encoder.head.mu.weight", "rgbd_encoder.head.logvar.weight"]
        return names

    def train(self, mode: bool = True) -> CassNet:
        """``nn.Module.train``, but modules frozen by :meth:`set_stage` stay in eval mode,
        and in stage 3 the shared PointNet's BatchNorm layers too (:meth:`frozen_norms`)."""
        super().train(mode)
        if mode and self._stage is not None:
            keep = {id(m) for m in self.stage_modules(self._stage)}
            for child in self.children():
                if id(child) not in keep:
                    child.eval()
            for norm in self.frozen_norms(self._stage):
                norm.eval()
        return self

    def frozen_norms(self, stage: int) -> list[nn.Module]:
        """The BatchNorm layers that normalise with their running statistics (and do not
        update them) while ``stage`` trains their weights.

        Stage 3 with the shared PointNet (not ``no_dm``): every BatchNorm of
        ``vae.encoder``. That PointNet reads two inputs in a stage-3 step, canonical
        shapes (the VAE) and centred partial patches (F_geo); in training mode each call
        would normalise by its own batch and move the running statistics twice, so F_geo
        at inference would be normalised unlike either. Frozen, both paths are normalised
        as at inference and as in stage 2 (where the encoder is frozen whole): by the
        statistics of stage 1, the only stage in which the encoder sees one input. Its
        affine weights still train. Other stages and modules: none.
        """
        check_stage(stage)
        if stage != 3 or self.geo_encoder is not None:
            return []
        return [
            m for m in self.vae.encoder.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)
        ]

    # ------------------------------------------------------------------ forward

    def forward(self, batch: dict[str, Tensor], stage: int) -> dict[str, Tensor]:
        """Training forward: the losses of a stage.

        Stage 1: ``loss = cass``, L_CASS = ``cd_3d + cd_rgbd + kl_weight * kl +
        box_weight * box`` (with ``no_bm`` the same sum plus ``code_weight * code_l2``, the
        two halves decoded apart). Stage 2:
        ``loss = pose``. Stage 3: ``loss = cass + pose_weight * pose``.

        ``cd_3d``: Chamfer (m^2) between ``shapes`` and their reconstruction (0 without
        shapes); ``cd_rgbd``: between the reconstruction from the RGB-D code and
        ``model_points`` (0 without the RGB-D half);
        ``kl``: KL of the mixed batch's posteriors, summed over channels, mean over the
        B3 + B rows (only the shapes' with ``no_bm``; 0 with ``no_vae``); ``box``:
        :func:`box_extent_loss` of every trained reconstruction against its target, mean
        over the rows (m^2); ``code_l2``:
        with ``no_bm``, squared L2 distance summed over channels between the RGB-D code
        and the 3D code of ``model_points`` (computed without gradient, in eval mode);
        ``pose``: mean ADD / ADD-S (m) with
        ``model_points``, plus ``rot_weight * rot`` (``rot``: :func:`rotation_loss`);
        ``rot_err`` (rad, against the loss's target, so with ``flip_canonical`` the
        turned one; for symmetric rows the angle between the y axes) and
        ``trans_err`` (m) diagnostics.

        Args:
            batch: see :mod:`cass.models.batch`. Stage 1 needs the RGB-D half ``rgb,
                choose, points, model_points`` or the shape half ``shapes`` or both; stages
                2 and 3 need ``rgb, choose, points, class_id, model_points, R, t,
                symmetric``, and stage 3 uses ``shapes`` if present.
            stage: 1, 2 or 3; must match :meth:`set_stage` if that was called.

        Returns:
            ``"loss"``: the scalar to back-propagate; every other entry is a detached
            scalar for logging.

        Raises:
            InputError: on a bad stage, a stage other than the one set, or a bad batch.
        """
        check_stage(stage)
        if self._stage is not None and stage != self._stage:
            raise InputError(
                f"forward(stage={stage}) but set_stage({self._stage}) is in effect; call "
                f"set_stage({stage}) first"
            )
        has_shapes = "shapes" in batch
        has_rgbd = any(k in batch for k in KEYS_PREDICT)
        if stage == 1 and not (has_rgbd or has_shapes):
            raise InputError(
                "batch for stage 1: expected the RGB-D half "
                f"({', '.join(KEYS_STAGE[1])}) or the shape half ('shapes'), got keys "
                f"{sorted(batch) if isinstance(batch, dict) else type(batch).__name__}"
            )
        if stage > 1 or has_rgbd:
            check_batch(batch, KEYS_STAGE[stage])
        if has_shapes:
            check_batch(batch, KEYS_SHAPES)
        cfg = self.cfg
        need_cass = stage in (1, 3)
        need_pose = stage in (2, 3)
        rgbd = None
        if has_rgbd and (need_cass or not cfg.no_cass):
            rgbd = self.rgbd_encoder(batch["rgb"], batch["choose"], batch["points"])
        ref = batch["points"] if has_rgbd else batch["shapes"]
        out: dict[str, Tensor] = {}
        loss = ref.new_zeros(())
        if need_cass:
            terms = self._cass_terms(batch, rgbd, ref)
            cass = terms.pop("cass")
            loss = loss + cass
            out["cass"] = cass.detach()
            out.update({k: v.detach() for k, v in terms.items()})
        if need_pose:
            pose = self._pose(batch, rgbd)
            lp, lrot = self._pose_loss(pose, batch)
            if lrot is not None:
                out["rot"] = lrot.detach()
            loss = loss + (cfg.pose_weight if stage == 3 else 1.0) * lp
            out["pose"] = lp.detach()
            out.update(_pose_errors(pose, batch, self._rotation_target(batch)))
        out["loss"] = loss
        return out

    def _cass_terms(
        self, batch: dict[str, Tensor], rgbd: Latent | None, ref: Tensor
    ) -> dict[str, Tensor]:
        cfg = self.cfg
        zero = ref.new_zeros(())
        shapes = batch.get("shapes")
        n3 = 0 if shapes is None else shapes.shape[0]
        shape_lat = self.vae(shapes) if n3 else None
        model_points = batch.get("model_points")
        if not cfg.no_bm:
            lats = [lat for lat in (shape_lat, rgbd) if lat is not None]
            recon = self.decoder(torch.cat([lat.code for lat in lats]))
            cd_3d = chamfer_distance(recon[:n3], shapes).mean() if n3 else zero
            cd_rgbd = chamfer_distance(recon[n3:], model_points).mean() if rgbd else zero
            targets = [
                c for c, lat in ((shapes, shape_lat), (model_points, rgbd)) if lat is not None
            ]
            box = box_extent_loss(recon, torch.cat(targets)).mean()
            kl = _mixed_kl(lats)
            cass = cd_3d + cd_rgbd + cfg.kl_weight * kl + cfg.box_weight * box
            return {"cass": cass, "cd_3d": cd_3d, "cd_rgbd": cd_rgbd, "kl": kl, "box": box}
        # no_bm (the paper's "w/o BM"): no mixed batch, the two halves decoded apart, and
        # an L2 loss from the RGB-D code to the 3D encoder's code of the same instance's
        # canonical cloud added to L_CASS. The target is computed in eval mode: the VAE's
        # BatchNorm uses its running statistics (not those of this batch's few clouds) and
        # does not update them, and the code is the posterior mean.
        cd_rgbd, code_l2, box_rgbd = zero, zero, zero
        if rgbd is not None:
            with torch.no_grad(), _eval_mode(self.vae):
                target = self.vae(model_points).mu
            recon_rgbd = self.decoder(rgbd.mu)
            cd_rgbd = chamfer_distance(recon_rgbd, model_points).mean()
            box_rgbd = box_extent_loss(recon_rgbd, model_points).mean()
            code_l2 = (rgbd.mu - target).square().sum(dim=1).mean()
        cd_3d, kl, box = zero, zero, zero
        if shape_lat is not None:
            recon = self.decoder(shape_lat.code)
            cd_3d = chamfer_distance(recon, shapes).mean()
            box = box_extent_loss(recon, shapes).mean()
            kl = shape_lat.kl()
        box = box + box_rgbd
        cass = (
            cd_3d + cd_rgbd + cfg.kl_weight * kl + cfg.box_weight * box + cfg.code_weight * code_l2
        )
        return {
            "cass": cass,
            "cd_3d": cd_3d,
            "cd_rgbd": cd_rgbd,
            "kl": kl,
            "box": box,
            "code_l2": code_l2,
        }

    def _pose(self, batch: dict[str, Tensor], rgbd: Latent | None) -> _Pose:
        pose = self._pose_votes(batch, rgbd)
        if pose.votes is None:
            return pose
        votes = pose.votes
        R, t = pool_votes(votes.R, votes.offset, votes.confidence, self.cfg.vote_radius)
        return _Pose(R, t, votes)

    def _pose_votes(
        self, batch: dict[str, Tensor], rgbd: Latent | None, votes: int | None = None
    ) -> _Pose:
        """The global head's pose (``votes`` None), or the dense head's votes with each
        vote's ``offset`` made its translation (``R`` and ``t`` not pooled yet: None).

        In training the dense head votes at ``dense_points`` random points; in eval mode
        at every point, or with ``votes`` at that many evenly spaced ones (the observed
        points are a random sample already, so any subset is one too)."""
        points = batch["points"]
        centroid = points.mean(dim=1)
        feats = [] if self.cfg.no_cass else [rgbd.mu]
        f_pho, pixels = self.pho_feature.with_pixels(batch["rgb"], batch["choose"])
        feats.append(f_pho)
        per_point = self.geometry_encoder.point_features(points - centroid.unsqueeze(1))
        feats.append(pool_points(per_point, self.cfg.geo_pool))
        features = torch.cat(feats, dim=1)
        if not isinstance(self.pose_head, DensePoseHead):
            head = self.pose_head(features, batch["class_id"])
            return _Pose(head.R, centroid + head.offset)
        border = _border_features(batch) if self.cfg.border_inputs else None
        P, pick = points.shape[1], None
        if self.pose_head.training and self.cfg.dense_points < P:
            pick = torch.randperm(P, device=points.device)[: self.cfg.dense_points]
        elif not self.pose_head.training and votes and votes < P:
            pick = torch.linspace(0, P - 1, votes, device=points.device).long()
        if pick is not None:
            points, per_point, pixels = points[:, pick], per_point[:, :, pick], pixels[:, :, pick]
            border = None if border is None else border[:, :, pick]
        head = self.pose_head(
            features,
            per_point,
            batch["class_id"],
            pixels if self.cfg.dense_pixels else None,
            border,
        )
        return _Pose(None, None, head._replace(offset=points + head.offset))

    def _rotation_target(self, batch: dict[str, Tensor]) -> Tensor:
        """``(B, 3, 3)`` the rotation the pose loss trains towards: ``batch["R"]``, with
        ``flip_canonical`` turned end over end to face the camera for ``flip_categories``."""
        if not self.cfg.flip_canonical:
            return batch["R"]
        flips = torch.isin(batch["class_id"], self.flip_ids)
        return view_canonical_flip(batch["R"], batch["t"], flips)

    def _pose_loss(self, pose: _Pose, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor | None]:
        """L_pose (and its rotation term, if weighted); for dense votes, DenseFusion's
        confidence-weighted mean ``mean(L_s * c_s - w * log c_s)`` over the votes. With
        ``flip_canonical`` the ``flip_categories``' targets are turned to face the camera."""
        cfg = self.cfg
        model_points, t_gt, sym = (batch[k] for k in ("model_points", "t", "symmetric"))
        R_gt = self._rotation_target(batch)
        if pose.votes is None:
            R, t = pose.R, pose.t
        else:
            B, S = pose.votes.confidence.shape
            if model_points.shape[1] > _DENSE_LOSS_POINTS:
                keep = torch.randperm(model_points.shape[1], device=model_points.device)
                model_points = model_points[:, keep[:_DENSE_LOSS_POINTS]]

            def per_vote(x: Tensor) -> Tensor:  # (B, ...) -> (B * S, ...)
                return x.unsqueeze(1).expand(B, S, *x.shape[1:]).reshape(B * S, *x.shape[1:])

            model_points, R_gt, t_gt, sym = map(per_vote, (model_points, R_gt, t_gt, sym))
            R, t = pose.votes.R.reshape(B * S, 3, 3), pose.votes.offset.reshape(B * S, 3)
        per_row = pose_loss(model_points, R, t, R_gt, t_gt, sym)
        lrot = None
        if cfg.rot_weight > 0:
            rot_rows = rotation_loss(R, R_gt, sym)
            per_row = per_row + cfg.rot_weight * rot_rows
            lrot = rot_rows.mean()
        if pose.votes is None:
            return per_row.mean(), lrot
        # float32 and a floor: a half-precision sigmoid underflows to 0 and its log to -inf
        c = pose.votes.confidence.reshape(-1).float().clamp_min(1e-6)
        return (per_row * c - cfg.confidence_weight * torch.log(c)).mean(), lrot

    # ------------------------------------------------------------------ inference

    @torch.no_grad()
    def predict(self, batch: dict[str, Tensor], votes: int | None = None) -> dict[str, Tensor]:
        """Inference from RGB-D alone (the 3D encoder is not used). Call ``eval()`` first.

        Args:
            batch: ``rgb (B,3,H,W)``, ``choose (B,P)``, ``points (B,P,3)`` (camera frame,
                metres), ``class_id (B,)`` and, with ``model.border_inputs``, ``border
                (B,P,4)``; other keys are ignored.
            votes: the dense head votes at this many of the P points (evenly spaced);
                None or 0: at all of them.

        Returns:
            ``"R"`` ``(B, 3, 3)`` object-to-camera rotation; ``"t"`` ``(B, 3)`` translation,
            metres, camera frame; ``"recon"`` ``(B, M, 3)`` canonical metric cloud decoded
            from the RGB-D code;
            ``"size"`` ``(B, 3)`` its axis-aligned extent ``max - min`` per axis (the
            release reports ``2 * max|x|``, which equals it only for a cloud centred on
            its box); ``"code"`` ``(B, N)`` the CASS code (posterior mean);
            ``"confidence"`` ``(B,)`` in (0, 1], the dense head's highest vote confidence
            (trained to fall as that vote's pose loss rises; with pooled votes it is not
            the confidence of the returned pose itself; 1 for the global head, which has
            none).
        """
        return pool_prediction(self.predict_votes(batch, votes), self.cfg.vote_radius)

    def predict_votes(
        self, batch: dict[str, Tensor], votes: int | None = None
    ) -> dict[str, Tensor]:
        """:meth:`predict` before its votes are pooled into one pose (the part that
        :mod:`cass.onnx` exports; :func:`pool_prediction` finishes it).

        Returns:
            ``"recon"`` ``(B, M, 3)``, ``"code"`` ``(B, N)`` as :meth:`predict`;
            ``"vote_R"`` ``(B, S, 3, 3)``, ``"vote_t"`` ``(B, S, 3)`` and
            ``"vote_confidence"`` ``(B, S)``: the dense head's votes, or the global head's
            pose as one vote of confidence 1 (``S = 1``).
        """
        check_batch(batch, KEYS_PREDICT)
        rgbd = self.rgbd_encoder(batch["rgb"], batch["choose"], batch["points"])
        pose = self._pose_votes(batch, rgbd, votes)
        if pose.votes is None:
            cast = (pose.R[:, None], pose.t[:, None], pose.t.new_ones(pose.t.shape[0], 1))
        else:
            cast = (pose.votes.R, pose.votes.offset, pose.votes.confidence)
        return {
            "recon": self.decoder(rgbd.mu),
            "code": rgbd.mu,
            **dict(zip(VOTE_KEYS, cast, strict=True)),
        }


VOTE_KEYS = ("vote_R", "vote_t", "vote_confidence")


def pool_prediction(raw: dict[str, Tensor], vote_radius: float) -> dict[str, Tensor]:
    """:meth:`CassNet.predict`'s output from :meth:`CassNet.predict_votes`' (``raw``): the
    votes pooled (:func:`~cass.models.votes.pool_votes`; a single vote is the pose), the
    size and the confidence added."""
    R, t, confidence = (raw[k] for k in VOTE_KEYS)
    if R.shape[1] == 1:
        R, t = R[:, 0], t[:, 0]
    else:
        R, t = pool_votes(R, t, confidence, vote_radius)
    recon = raw["recon"]
    return {
        "R": R,
        "t": t,
        "recon": recon,
        "size": recon.amax(dim=1) - recon.amin(dim=1),
        "code": raw["code"],
        "confidence": confidence.amax(dim=1),
    }


def _border_features(batch: dict[str, Tensor]) -> Tensor:
    """``(B, 8, P)``: each point's ``border`` and, for every point, the object's maximum
    (over its P observed points, so over pixels with depth)."""
    if "border" not in batch:
        raise InputError(
            "batch is missing key 'border' (model.border_inputs is on); build items with "
            f"cass.datasets.item.make_item; it has {sorted(batch)}"
        )
    check_batch(batch, ("points", "border"))
    own = batch["border"].transpose(1, 2).to(batch["points"].dtype)  # (B, 4, P)
    return torch.cat([own, own.amax(dim=2, keepdim=True).expand_as(own)], dim=1)


@contextmanager
def _eval_mode(module: nn.Module):
    """``module`` and its children in eval mode inside the block, their modes restored."""
    modes = [(m, m.training) for m in module.modules()]
    module.eval()
    try:
        yield module
    finally:
        for m, mode in modes:
            m.train(mode)


def _mixed_kl(lats: list[Latent]) -> Tensor:
    """KL over the concatenated rows of several encoders' posteriors (0 if deterministic)."""
    var = [lat for lat in lats if lat.logvar is not None]
    if not var:
        return lats[0].mu.new_zeros(())
    mixed = Latent(
        torch.cat([lat.code for lat in var]),
        torch.cat([lat.mu for lat in var]),
        torch.cat([lat.logvar for lat in var]),
    )
    return mixed.kl()


@torch.no_grad()
def _pose_errors(pose: _Pose, batch: dict[str, Tensor], R_gt: Tensor) -> dict[str, Tensor]:
    """``rot_err`` (rad) against ``R_gt`` ``(B, 3, 3)``, the loss's target; ``trans_err`` (m)."""
    R, sym = pose.R, batch["symmetric"]
    cos_full = ((R * R_gt).sum(dim=(1, 2)) - 1.0) / 2.0
    cos_y = (R[:, :, 1] * R_gt[:, :, 1]).sum(dim=1)
    cos = torch.where(sym, cos_y, cos_full).clamp(-1.0, 1.0)
    return {
        "rot_err": torch.arccos(cos).mean(),
        "trans_err": (pose.t - batch["t"]).norm(dim=1).mean(),
    }


def count_parameters(model: nn.Module) -> dict[str, int]:
    """Parameter counts per direct submodule and in total (shared tensors counted once).

    Args:
        model: any module, typically a :class:`CassNet`.

    Returns:
        ``{child_name: count, ..., "total": count}``; children without parameters are left
        out.
    """
    counts: dict[str, int] = {}
    for name, child in model.named_children():
        c = sum(p.numel() for p in child.parameters())
        if c:
            counts[name] = c
    counts["total"] = sum(p.numel() for p in model.parameters())
    return counts

"""The :class:`Estimator`: one RGB-D frame and its detections -> 6D pose, size and shape.

Pipeline per frame: validate the inputs; segment (or take given detections); build each
object's crop and observed points exactly as in training; run the network on all objects
of the frame in one batch; centre each reconstruction on its box (the box is the
reconstruction's axis-aligned extent, paper 3.3, and the pose is moved to the box centre
so that NOCS-style ``[R|t]`` with ``+-size/2`` describes the box); then, each optional:
refine with ICP against the observed points, fit each reconstruction's code and pose to
them (:mod:`cass.inference.shape_fit`), stand objects exactly on the table plane (and
lay a lying bottle, can or mug on the end the end network, :mod:`cass.ends`, or its depth
shows, and turn a mug to face the handle its depth shows), and grow each box to hold the
object's observed points.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from cass.categories import IDS, by_id, by_name, has_handle, is_symmetric, resolve
from cass.datasets.item import InputSpec
from cass.datasets.window import depth_to_mm
from cass.ends.model import END_CATEGORIES, LOOK_ALIKE
from cass.errors import InputError
from cass.geometry.boxes import center_on_box, grow_box_to_points
from cass.geometry.projection import backproject_mask
from cass.inference.handle import face_handle
from cass.inference.icp import refine_pose
from cass.inference.inputs import (
    check_depth_units,
    check_frame,
    object_input,
    resolve_intrinsics,
)
from cass.inference.pipeline import (
    BOX_NEAR_M,
    BOX_PERCENTILE,
    Pipeline,
    auto_shape,
    parse_refine,
    parse_shape,
)
from cass.inference.pipeline import auto_refine as default_auto_refine  # (a parameter's name)
from cass.inference.records import Detection, ObjectEstimate
from cass.inference.shape_fit import fit_shape
from cass.inference.table import (
    choose_end,
    choose_mug_end,
    fit_table_plane,
    lay_on_end,
    rest_on_table,
    touches,
)
from cass.models.cass_net import pool_prediction

__all__ = ["DEFAULT_VOTES", "Estimator", "SkippedObjectWarning", "UntrainedCategoryWarning"]

# what the network reads of each item (``border`` only with model.border_inputs)
KEYS = ("rgb", "choose", "points", "class_id", "border")
# votes of the dense pose head per object at inference (of spec.n_points; measured:
# docs/results.md, Design choices); 0 would be every point
DEFAULT_VOTES = 0
ICP_POINTS = 500  # observed points for ICP, the table and the box: distinct mask pixels, at most
# refine's ICP keeps the translation along its least-constrained direction when that is
# constrained less than this fraction of the best (a laptop's hinge; refine_pose's
# lock_weak; measured: docs/results.md, Design choices)
ICP_LOCK_WEAK = 0.35


class SkippedObjectWarning(UserWarning):
    """An object was left out (e.g. too few depth points in its mask)."""


class UntrainedCategoryWarning(SkippedObjectWarning):
    """Objects of categories the model was not trained on were left out."""


def _device(name: str) -> torch.device:
    from cass.training.trainer import select_device

    return select_device(name)


class Estimator:
    """A trained CASS network ready for inference.

    Args:
        net: a :class:`cass.models.CassNet` (moved to ``device`` and put in eval mode).
        categories: the names of the categories the model was trained on (its class ids
            are their NOCS ids, :mod:`cass.categories`, whether all six or some).
        spec: crop size and point counts the network was trained with.
        device: where to run.
        auto_refine: the refinement ``refine="auto"`` applies (default:
            :func:`cass.inference.pipeline.auto_refine` of ``categories``).
        end_network: a :class:`cass.ends.EndClassifier` for ``ends="network"`` (and what
            ``ends="auto"`` then means), or ``None``.
        votes: the dense pose head votes at this many of each object's observed points
            (:meth:`cass.models.CassNet.predict`); ``None``: :data:`DEFAULT_VOTES`; ``0``:
            at all of them.

    Use :meth:`from_checkpoint` to load one; :meth:`predict` on a frame.
    """

    def __init__(
        self,
        net,
        categories: Sequence[str],
        spec: InputSpec,
        device="cpu",
        auto_refine: str | None = None,
        end_network=None,
        votes: int | None = None,
    ):
        votes = DEFAULT_VOTES if votes is None else votes
        if isinstance(votes, bool) or not isinstance(votes, int) or votes < 0:
            raise InputError(f"votes={votes!r}: expected a whole number >= 0 (0: every point)")
        self.votes = votes
        self.device = torch.device(device)
        self.net = net.to(self.device).eval()
        # cass.onnx.use_onnx swaps in its graph; None for the NOCS baseline (predict itself)
        self.forward_votes = getattr(self.net, "predict_votes", None)
        self.backend = "torch"
        self.categories = list(categories)
        self.class_ids = tuple(sorted(by_name(c).id for c in self.categories))
        self.spec = spec
        self.source = "<in memory>"
        if auto_refine is None:
            auto_refine = default_auto_refine(self.categories)
        parse_refine(auto_refine, self.categories)
        self.auto_refine = auto_refine  # what refine="auto" means for this model
        self.end_network = end_network

    def resolve(self, pipeline: Pipeline | None = None) -> Pipeline:
        """``pipeline`` (default :class:`Pipeline()`) with ``refine="auto"`` replaced by
        :attr:`auto_refine`, ``shape="auto"`` and ``ends="auto"`` by what they mean here
        (and ``ends`` by ``"depth"`` when ``table`` is not ``"snap"``, which alone asks
        about ends), ``score="auto"`` by ``"joint"`` (no segmenter is known here; resolve
        it first with :meth:`Pipeline.for_segmenter`): the steps that will really run on
        this model.

        Raises:
            InputError: on a refinement naming a category the model does not have, or
                ``ends="network"`` without an end network.
        """
        pipeline = Pipeline() if pipeline is None else pipeline
        pipeline = pipeline.for_segmenter("")  # score "auto" without a segmenter: joint
        if pipeline.refine == "auto":
            pipeline = pipeline.replace(refine=self.auto_refine)
        if pipeline.shape == "auto":
            pipeline = pipeline.replace(shape=auto_shape(self.categories))
        if not hasattr(self.net, "decoder"):  # the NOCS baseline: no shape space to fit in
            pipeline = pipeline.replace(shape="network")
        if pipeline.table != "snap":
            pipeline = pipeline.replace(ends="depth")  # only the snap chooses ends: no network
        elif pipeline.ends == "auto":
            pipeline = pipeline.replace(ends="depth" if self.end_network is None else "network")
        if pipeline.ends == "network" and self.end_network is None:
            raise InputError("ends='network': this estimator has no end network (--end-network)")
        parse_refine(pipeline.refine, self.categories)
        parse_shape(pipeline.shape, self.categories)
        return pipeline

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path | None = None,
        device: str = "auto",
        categories=None,
        end_network: str | Path | bool | None = True,
        votes: int | None = None,
        backend: str = "torch",
        onnx_dir: str | Path | None = None,
    ) -> Estimator:
        """Load ``model.pt`` / ``checkpoint.pt`` of ``cass train`` (default: the bundled model).

        Args:
            path: the checkpoint, or ``None`` for :func:`cass.pretrained.model_path`.
            device: ``auto`` (CUDA when available), ``cpu``, ``cuda``, ``cuda:1`` ...
            categories: if given, the categories the caller expects; a checkpoint made for
                others is refused.
            end_network: an ``ends.pt`` of ``cass train-ends``, ``True`` for the bundled
                one (:func:`cass.pretrained.ends_path`), ``False`` or ``None`` for none.
            votes: as for :class:`Estimator`.
            backend: ``"torch"``, or ``"onnx"`` to run the pose and end networks with
                onnxruntime (:func:`cass.onnx.use_onnx`; the graphs of ``onnx_dir``, or
                exported to a cache on first use).
            onnx_dir: a folder of ``cass export --format onnx``.

        Raises:
            InputError: missing or foreign file, or other categories than asked.
        """
        from cass.models import ModelConfig, build_net
        from cass.training.checkpoint import load_checkpoint

        if path is None:
            from cass.pretrained import model_path

            path = model_path()
        ckpt = load_checkpoint(path)
        for key in ("model", "model_config", "categories", "config"):
            if key not in ckpt:
                raise InputError(f"checkpoint {path}: no {key!r} entry (not a cass model)")
        cats = list(ckpt["categories"])
        if categories is not None:
            asked = [c.name for c in resolve(categories)]
            if asked != cats:
                raise InputError(f"checkpoint {path} was made for categories {cats}, not {asked}")
        try:
            mcfg = ModelConfig.from_dict(ckpt["model_config"])
            net = build_net(mcfg)
            net.load_state_dict(ckpt["model"])
        except (InputError, RuntimeError, TypeError) as exc:
            raise InputError(
                f"checkpoint {path}: weights do not fit its model config ({exc})"
            ) from None
        beyond = [c for c in cats if by_name(c).id > mcfg.num_classes]
        if beyond:
            raise InputError(
                f"checkpoint {path}: categories {beyond} have NOCS class ids beyond the "
                f"model's num_classes={mcfg.num_classes}"
            )
        data = ckpt["config"].get("data", {})
        spec = InputSpec(
            crop_size=int(data.get("crop_size", 128)),
            resize=bool(data.get("resize", True)),
            n_points=mcfg.n_obs_points,
            n_model_points=mcfg.n_points,
        )
        ends = None
        if end_network not in (False, None):
            from cass.ends import EndClassifier

            ends_file = None if end_network is True else end_network
            ends = EndClassifier.from_file(ends_file, _device(device))
        est = cls(net, cats, spec, _device(device), end_network=ends, votes=votes)
        est.source = str(path)
        from cass.onnx import apply_backend

        apply_backend(backend, onnx_dir, estimator=est)
        return est

    def predict(
        self,
        rgb: np.ndarray,
        depth: np.ndarray,
        intrinsics,
        detections: Sequence[Detection] | None = None,
        segmenter: Callable[[np.ndarray, np.ndarray], list[Detection]] | None = None,
        pipeline: Pipeline | None = None,
        seed: int = 0,
        depth_name: str = "depth",
    ) -> list[ObjectEstimate]:
        """Estimate every detected object of one frame.

        Args:
            rgb: ``(H, W, 3)`` uint8 RGB.
            depth: ``(H, W)`` depth in metres (0 or NaN = missing), registered to ``rgb``.
            intrinsics: ``"camera"``, ``"real"``, ``"fx,fy,cx,cy"``, a ``(3, 3)`` matrix or
                an :class:`~cass.geometry.projection.Intrinsics`.
            detections: the objects' masks and classes; or give ``segmenter``.
            segmenter: ``(rgb, depth) -> detections``, e.g. a
                :class:`cass.segmentation.BuiltinSegmenter`.
            pipeline: the steps after the network (default :class:`Pipeline()`, the
                validated ones): ``refine``: ICP against the observed points, for all
                objects or some categories (``"auto"``: :attr:`auto_refine`); ``shape``:
                ``"fit"``, after ICP each reconstruction's code and pose are fitted to
                the observed points (:func:`~cass.inference.shape_fit.fit_shape`), for all
                objects or some categories (``"auto"``:
                :func:`~cass.inference.pipeline.auto_shape`), or ``"network"``; ``score``:
                ``"joint"``, each object's :attr:`ObjectEstimate.score` is its detection
                score times the pose head's confidence, or ``"detection"``; ``table``:
                ``"snap"``, objects resting on the table plane found around them are set
                exactly upright or on their side (:mod:`cass.inference.table`;
                :attr:`ObjectEstimate.rest`), a lying bottle, can or mug is laid on the
                end that ``ends`` finds (:attr:`ObjectEstimate.flipped`), and a mug is
                turned about its axis to face the handle seen in its depth
                (:func:`~cass.inference.handle.face_handle`;
                :attr:`ObjectEstimate.handle_turned`), ``"level"`` the rest pose only,
                ``"none"`` no change; ``box``: ``"grow"``,
                after the steps above the reconstruction's box is grown along each object
                axis to hold the observed depth points within :data:`BOX_NEAR_M` of the
                reconstruction (:func:`~cass.geometry.boxes.grow_box_to_points`; the
                reconstruction keeps its place in the camera frame), or ``"recon"``;
                ``ends``: ``"network"``, the end network (:attr:`end_network`,
                :mod:`cass.ends`) says whether the estimate lies on the wrong end, and a
                bottle or can is laid on the end it chose (the other one by a half turn
                about the table normal) and refined with ICP either way
                (:func:`~cass.inference.table.lay_on_end`), a mug turned about its own x
                axis when told, without ICP; or ``"depth"``, the end whose reconstruction
                fits the observed points better after ICP
                (:func:`~cass.inference.table.choose_end`) or, for a mug, without ICP,
                fits them and leaves room in the depth better
                (:func:`~cass.inference.table.choose_mug_end`).
            seed: seeds the choice of observed points (results are deterministic).
            depth_name: how warnings name the depth (e.g. its file).

        Returns:
            One :class:`ObjectEstimate` per usable detection, in the detections' order.
            A detection with fewer than ``spec.min_points`` depth pixels, or of a category
            the model was not trained on, is skipped with a :class:`SkippedObjectWarning`.
        """
        rgb, depth = check_frame(rgb, depth)
        H, W = depth.shape
        intr = resolve_intrinsics(intrinsics, W, H)
        steps = self.resolve(pipeline)
        mode, refined_ids = parse_refine(steps.refine, self.categories)
        shape, fitted_ids = parse_shape(steps.shape, self.categories)
        score, table, box = steps.score, steps.table, steps.box
        check_depth_units(depth, depth_name)
        if detections is None:
            if segmenter is None:
                raise InputError("predict: give detections or a segmenter")
            if getattr(segmenter, "takes_intrinsics", False):  # names objects from 3D
                detections = segmenter(rgb, depth, K=intr.K)
            else:
                detections = segmenter(rgb, depth)
        dets, items, masks = self._inputs(rgb, depth, intr.K, detections, seed)
        if not items:
            return []
        out = self._run(items)
        plane = None
        if table != "none":
            plane = fit_table_plane(depth, intr.K, masks, seed)  # around every detection
        objects = []
        for j, (det, item) in enumerate(zip(dets, items, strict=True)):
            R = out["R"][j].astype(np.float64)
            if "box_centred" in out and bool(out["box_centred"][j]):  # the NOCS baseline
                t_box, size, recon = out["t"][j].astype(np.float64), out["size"][j], out["recon"][j]
            else:
                t_box, size, recon = center_on_box(
                    R, out["t"][j].astype(np.float64), out["recon"][j]
                )
            confidence = float(out["confidence"][j])
            obj = ObjectEstimate(
                class_id=det.class_id,
                score=float(det.score) * (confidence if score == "joint" else 1.0),
                detection_score=float(det.score),
                class_scores=det.class_scores,
                pose_confidence=confidence,
                R=R,
                t=t_box,
                size=size.astype(np.float64),
                recon=recon.astype(np.float32),
                mask=det.mask,
                n_points=int(item["n_valid"]),
            )
            refined = mode != "none" and (refined_ids is None or det.class_id in refined_ids)
            fitted = shape == "fit" and (fitted_ids is None or det.class_id in fitted_ids)
            if refined or fitted or plane is not None or box == "grow":
                observed, pixels = _observed_points(depth, intr.K, det.mask, ICP_POINTS, seed + j)
            if refined:
                obj = _refined(obj, observed, scale=mode == "icp-scale")
            if fitted:
                self._fit_shape(obj, out["code"][j], out["recon"][j], observed)
            if plane is not None and touches(plane, observed):
                obj.R, obj.rest = rest_on_table(obj.R, plane)
                if table == "snap" and obj.rest == "lying":
                    colors = rgb[pixels[:, 0], pixels[:, 1]]
                    self._lay_on_end(obj, observed, colors, plane, depth, intr.K, steps.ends, seed)
                if table == "snap" and has_handle(obj.class_id):
                    obj.R, obj.t, obj.handle_turned = face_handle(obj.recon, obj.R, obj.t, observed)
            if box == "grow":
                _grow_box(obj, observed)
            objects.append(obj)
        return objects

    def _lay_on_end(self, obj, observed, colors, plane, depth, K, ends: str, seed: int) -> None:
        """Lay ``obj``, lying on ``plane``, on the end the end network shows
        (``ends="network"``, bottles, cans and mugs) or the depth does (``"depth"``, and
        for other categories symmetric about ``y``: :func:`choose_end`,
        :func:`choose_mug_end`).

        Args:
            obj: the estimate, changed in place. observed: ``(P, 3)`` its depth points,
                camera frame. colors: ``(P, 3)`` uint8 RGB of their pixels.
            plane: the table. depth: ``(H, W)`` metres. K: ``(3, 3)``.
            ends: ``"network"`` or ``"depth"``. seed: seeds the network's point subsets.
        """
        category = by_id(obj.class_id).name
        if ends == "network" and category in END_CATEGORIES:
            logit = self.end_network.turn_logit(
                category, observed, colors, obj.R, obj.t, obj.size, seed
            )
            obj.flipped = bool(logit > 0)
            if has_handle(obj.class_id):
                if obj.flipped:
                    obj.R = obj.R @ LOOK_ALIKE
            else:
                obj.R, obj.t = lay_on_end(obj.recon, obj.R, obj.t, observed, plane, obj.flipped)
        elif has_handle(obj.class_id):
            obj.R, obj.flipped = choose_mug_end(obj.recon, obj.R, obj.t, observed, depth, K)
        elif is_symmetric(obj.class_id):
            obj.R, obj.t, obj.flipped = choose_end(obj.recon, obj.R, obj.t, observed, plane)

    def _fit_shape(self, obj: ObjectEstimate, code, network_recon, observed) -> None:
        """Fit ``obj``'s code and pose to ``observed`` (:func:`fit_shape`); its box
        becomes the fitted cloud's."""
        offset = obj.scale * network_recon[0] - obj.recon[0]  # the shift that centred it
        fit = fit_shape(self.net.decoder, code, (obj.scale, offset), obj.R, obj.t, observed)
        if not fit.after < fit.before:
            return
        obj.R = fit.R
        obj.t, obj.size, recon = center_on_box(fit.R, fit.t, fit.recon)
        obj.recon = recon.astype(np.float32)
        obj.shape_fitted = True

    def _inputs(self, rgb, depth, K, detections, seed):
        depth_mm = depth_to_mm(depth)  # the unit the model was trained on
        H, W = depth.shape
        dets, items, untrained, masks = [], [], [], []
        for i, det in enumerate(detections):
            mask = np.asarray(det.mask, dtype=bool)
            if mask.shape != (H, W):
                raise InputError(
                    f"detection {i}: mask is {mask.shape[1]}x{mask.shape[0]}, the frame {W}x{H}"
                )
            if det.class_id not in self.class_ids:
                if det.class_id not in IDS:
                    raise InputError(
                        f"detection {i}: class id {det.class_id} is not a NOCS class id "
                        f"{sorted(IDS)}"
                    )
                untrained.append(det.category)
                masks.append(mask)  # not estimated, but still kept out of the table's ring
                continue
            item = object_input(rgb, depth_mm, mask, K, det.class_id, self.spec, seed + i)
            if item is None:
                n = int(np.count_nonzero(mask & (depth_mm > 0)))
                warnings.warn(
                    f"detection {i} ({det.category}, score {det.score:.2f}): {n} depth "
                    f"points in its mask, fewer than {self.spec.min_points}; skipped",
                    SkippedObjectWarning,
                    stacklevel=3,
                )
                continue
            dets.append(Detection(det.class_id, det.score, mask, det.instance_id, det.class_scores))
            items.append(item)
            masks.append(mask)
        if untrained:
            warnings.warn(
                f"{len(untrained)} detection(s) of categories the model was not trained on "
                f"({', '.join(sorted(set(untrained)))}; it knows {', '.join(self.categories)}) "
                "skipped",
                UntrainedCategoryWarning,
                stacklevel=3,
            )
        return dets, items, masks

    @torch.no_grad()
    def _run(self, items: list[dict]) -> dict[str, np.ndarray]:
        batch = {k: torch.stack([it[k] for it in items]).to(self.device) for k in KEYS}
        if self.forward_votes is None:  # the NOCS baseline: its own pose and box
            out = self.net.predict(batch)
        else:
            out = pool_prediction(self.forward_votes(batch, self.votes), self.net.cfg.vote_radius)
        keys = ("R", "t", "recon", "code", "confidence", "size", "box_centred")
        return {k: out[k].float().cpu().numpy() for k in keys if k in out}


def _observed_points(depth, K, mask, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``n`` distinct back-projected depth points of ``mask``, ``(<=n, 3)``, and their
    ``(<=n, 2)`` frame pixels (row, col)."""
    points, pixels = backproject_mask(depth, K, mask)
    if len(points) > n:
        keep = np.sort(np.random.default_rng(seed).choice(len(points), n, replace=False))
        points, pixels = points[keep], pixels[keep]
    return points, pixels


def _grow_box(obj: ObjectEstimate, observed: np.ndarray) -> None:
    """Grow ``obj``'s box to hold the points of ``observed`` (``(N, 3)``) that lie near its
    reconstruction, moving its centre with it."""
    from scipy.spatial import cKDTree

    near = observed[cKDTree(obj.recon_camera).query(observed)[0] <= BOX_NEAR_M]
    if len(near) == 0:
        return
    t, size, shift = grow_box_to_points(obj.R, obj.t, obj.size, near, BOX_PERCENTILE)
    obj.grown = bool(np.any(size > obj.size + 1e-6))  # by more than float rounding
    obj.t, obj.size = t, size
    obj.recon = (obj.recon - shift).astype(np.float32)


def _refined(obj: ObjectEstimate, observed: np.ndarray, scale: bool) -> ObjectEstimate:
    res = refine_pose(obj.recon, obj.R, obj.t, observed, scale=scale, lock_weak=ICP_LOCK_WEAK)
    if not res.changed:
        return obj
    obj.R, obj.t = res.R, res.t
    obj.scale = float(res.scale)
    obj.size = obj.size * res.scale
    obj.recon = (obj.recon * res.scale).astype(np.float32)
    obj.refined = True
    return obj

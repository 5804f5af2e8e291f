"""Validation during training: the NOCS metrics and the reconstruction CD on the val split.

Masks are the ground-truth ones (every annotated instance is detected, with detection
score 1), so the numbers measure pose, size and shape, not detection. The AP ranks each
object by the network's pose confidence (1 for the global head), the score ``cass infer
--score joint`` gives with ground-truth masks: with all scores tied, NOCS AP would rank
in input order.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import torch

from cass.geometry.boxes import center_on_box

__all__ = ["predictions_to_results", "make_validator", "VAL_METRICS"]

VAL_METRICS = ("IoU25", "IoU50", "IoU75", "5deg2cm", "5deg5cm", "10deg2cm", "10deg5cm", "10deg10cm")


_PREDICTED = ("R", "t", "size", "recon", "confidence")  # the predict() outputs scored


def _pose_matrix(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def predictions_to_results(items: list[dict], preds: list[dict]) -> list[dict]:
    """Group per-instance ground truth and predictions into per-frame NOCS result dicts.

    Args:
        items: instance items (``frame``, ``class_id``, ``R``, ``t``, ``size``,
            ``symmetric``, ``model_points`` as numpy or tensors).
        preds: matching predictions (``R`` (3,3), ``t`` (3,), ``recon`` (M,3), optional
            ``confidence``, the score, default 1); the box is the reconstruction's
            extent, centred as the Estimator does
            (:func:`cass.geometry.boxes.center_on_box`), or, where ``box_centred`` is
            true (the NOCS baseline), ``t`` and ``size`` as predicted.

    Returns:
        One dict per frame with the keys :mod:`cass.evaluation` reads (poses as ``[R|t]``
        with metric extents, which the metrics treat like ``[sR|t]`` with normalised ones).
    """
    frames: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for item, pred in zip(items, preds, strict=True):
        f = frames[str(item["frame"])]
        cid = int(item["class_id"])
        f["gt_class_ids"].append(cid)
        f["gt_RTs"].append(_pose_matrix(np.asarray(item["R"], float), np.asarray(item["t"], float)))
        f["gt_scales"].append(np.asarray(item["size"], float))
        # a symmetric mug is one whose handle is hidden
        f["gt_handle_visibility"].append(0 if cid == 6 and bool(item["symmetric"]) else 1)
        f["gt_clouds"].append(np.asarray(item["model_points"], float))
        f["pred_class_ids"].append(cid)
        R = np.asarray(pred["R"], float)
        if bool(pred.get("box_centred", False)):  # the NOCS baseline's own box
            t_box, size, recon = np.asarray(pred["t"], float), pred["size"], pred["recon"]
        else:
            t_box, size, recon = center_on_box(R, np.asarray(pred["t"], float), pred["recon"])
        f["pred_RTs"].append(_pose_matrix(R, t_box))
        f["pred_scales"].append(np.asarray(size, float))
        f["pred_scores"].append(float(pred.get("confidence", 1.0)))
        f["pred_clouds"].append(np.asarray(recon, float))
    out = []
    for name, f in frames.items():
        rec = {k: (np.asarray(v) if not k.endswith("clouds") else v) for k, v in f.items()}
        rec["image_path"] = name
        out.append(rec)
    return out


def instance_batches(dataset, indices, batch_size: int = 16):
    """Yield ``(items, batch)``: dataset items ``indices`` in chunks, and each chunk's tensors
    stacked into a batch (``(b, ...)`` per key; non-tensor keys are left out)."""
    for start in range(0, len(indices), batch_size):
        chunk = [dataset[int(i)] for i in indices[start : start + batch_size]]
        yield (
            chunk,
            {
                k: torch.stack([c[k] for c in chunk])
                for k in chunk[0]
                if torch.is_tensor(chunk[0][k])
            },
        )


def predict_instances(net, dataset, indices, device, batch_size: int = 16):
    """Run ``net.predict`` (eval mode, no gradients) on dataset items ``indices``.

    Returns:
        ``(items, preds)``: the items as numpy dicts and per-item ``R, t, size, recon,
        confidence``.
    """
    from cass.training.trainer import to_device

    net.eval()
    items, preds = [], []
    with torch.no_grad():
        for chunk, batch in instance_batches(dataset, indices, batch_size):
            out = net.predict(to_device(batch, device))
            for j, c in enumerate(chunk):
                items.append({k: (v.numpy() if torch.is_tensor(v) else v) for k, v in c.items()})
                keys = [k for k in (*_PREDICTED, "box_centred") if k in out]
                preds.append({k: out[k][j].float().cpu().numpy() for k in keys})
    return items, preds


def score(items, preds, **evaluator_options):
    """Score instance predictions.

    Returns:
        ``(report, medians)``: the :class:`~cass.evaluation.EvaluationReport` and the
        per-class medians of the per-object errors
        (:func:`~cass.evaluation.object_errors.median_errors`).
    """
    from cass.evaluation import NocsEvaluator
    from cass.evaluation.io import validate_record
    from cass.evaluation.object_errors import median_errors, object_errors

    evaluator = NocsEvaluator(**evaluator_options)
    rows = []
    for record in predictions_to_results(items, preds):
        frame = validate_record(record, f"frame {record['image_path']}")
        evaluator.process(frame)
        rows += object_errors(frame)
    return evaluator.evaluate(), median_errors(rows)


def make_validator(cfg, model_config: dict, device: torch.device, batch_size: int = 16):
    """A ``(net, step) -> {metric: value}`` function over the config's val split.

    Returns ``None``, with a warning that says why, when the data has no such split
    (validation is then skipped).
    """
    import warnings

    from cass.datasets.reader import NocsDataset
    from cass.errors import InputError
    from cass.training.distributed import DistInfo
    from cass.training.trainer import build_instances

    d = cfg.data
    try:
        NocsDataset(d.root, d.val_split)  # a cass tree's split or a NOCS one (camera_val, ...)
    except InputError as exc:
        warnings.warn(f"validation skipped: {exc} (set data.val_split)", stacklevel=2)
        return None
    dataset = build_instances(cfg, model_config, d.val_split, None, DistInfo())
    n = len(dataset) if d.val_instances <= 0 else min(d.val_instances, len(dataset))
    if n == 0:
        return None
    indices = np.linspace(0, len(dataset) - 1, n).round().astype(int)

    def validate(net, step: int) -> dict[str, float]:
        report, medians = score(*predict_instances(net, dataset, indices, device, batch_size))
        mean = report.metrics["mean"] or {}
        scores = {k: float(mean[k]) for k in VAL_METRICS if mean.get(k) is not None}
        recon = report.reconstruction_table()
        if recon and recon.get("mean"):
            scores["CD"] = float(recon["mean"]["CD"])
        # the APs of a class sit near 0 until its errors are small; the medians move first
        for name, errors in medians.items():
            if np.isfinite(errors["rot_deg"]):
                scores[f"rot_deg/{name}"] = float(errors["rot_deg"])
        return scores

    return validate


def load_model_and_split(checkpoint, data: str, split: str):
    """A checkpoint's network (on the CPU, train mode) and a split's instances, built with
    the checkpoint's own config (no augmentation).

    Returns:
        ``(net, dataset)``: the :class:`~cass.models.CassNet` and its
        :class:`~cass.datasets.instances.InstanceDataset` of ``data``'s ``split``.
    """
    from cass.training.checkpoint import load_checkpoint
    from cass.training.config import config_from_dict
    from cass.training.distributed import DistInfo
    from cass.training.trainer import build_instances, build_model

    ckpt = load_checkpoint(checkpoint)
    cfg = config_from_dict(ckpt["config"], str(checkpoint))
    cfg.data.root = str(data)
    net, model_config = build_model(cfg)
    net.load_state_dict(ckpt["model"])
    return net, build_instances(cfg, model_config, split, None, DistInfo())


def evaluate_checkpoint(checkpoint, data: str, split: str, out_dir, device: str = "auto"):
    """Score a trained model on a split with ground-truth masks; writes the NOCS result
    pickles (``results_*.pkl``, scorable by ``cass evaluate``) and the report to ``out_dir``.

    Returns:
        the :class:`~cass.evaluation.EvaluationReport`.
    """
    from pathlib import Path

    from cass.evaluation import save_result
    from cass.training.trainer import select_device

    net, dataset = load_model_and_split(checkpoint, data, split)
    dev = select_device(device)
    net.to(dev)
    items, preds = predict_instances(net, dataset, np.arange(len(dataset)), dev)
    out = Path(out_dir)
    for record in predictions_to_results(items, preds):
        name = record["image_path"].replace("/", "_")
        save_result(out / "results" / f"results_{name}.pkl", record)
    report, _ = score(items, preds)
    report.write(out)
    return report


def main(argv=None) -> int:
    """``python -m cass.training.validate CHECKPOINT DATA [--split test] --out DIR``."""
    import argparse

    p = argparse.ArgumentParser(description=evaluate_checkpoint.__doc__)
    p.add_argument("checkpoint")
    p.add_argument("data")
    p.add_argument("--split", default="test")
    p.add_argument("--out", required=True)
    p.add_argument("--device", default="auto")
    a = p.parse_args(argv)
    report = evaluate_checkpoint(a.checkpoint, a.data, a.split, a.out, a.device)
    print(report.markdown())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

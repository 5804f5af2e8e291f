"""Inference latency on CPU (and CUDA when present): segmentation, the network per object
and per frame, ICP, the shape fit, the table snap, the box growing, and frames/s end to end.

    python benchmarks/bench_infer.py [--checkpoint MODEL] [--segmenter CKPT] [--frames 20]
        [--objects 5] [--threads 2] [--device cpu]

Frames are generated on the fly (test split, unseen instances) with exactly ``--objects``
annotated objects each where the scene allows it. Per frame: the builtin segmenter on the
full 640x480 frame, then the estimator on the ground-truth masks of the frame's objects
(so every frame has the same object count), then ICP, then the shape fit (each call of
:func:`~cass.inference.shape_fit.fit_shape` that the default pipeline makes timed on its
own; it fits cameras and laptops), then the table snap (``level``: plane
fit and rest-pose turns; ``snap`` adds the end network's answer for each lying bottle, can
and mug, the ICP that lays a bottle or can on its end and the handle turn of mugs, each
call of :meth:`~cass.ends.EndClassifier.turn_logit`,
:func:`~cass.inference.table.lay_on_end` and :func:`~cass.inference.handle.face_handle`
timed on its own), then the box
growing. Medians over ``--frames`` frames after 2 warm-up frames. "per object (batch 1)"
runs each object alone; "segment + estimate" is the default pipeline without ICP (shape
fit, table snap and box growing on), and once more without the shape fit.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time

import torch

from cass.datasets.generate import GenerateConfig, generate
from cass.datasets.reader import NocsDataset
from cass.inference import estimator as estimator_module
from cass.inference.estimator import Estimator
from cass.inference.pipeline import Pipeline
from cass.inference.segmenters import BuiltinFrameSegmenter, GtSegmenter


def _ms(fn, *args, **kwargs) -> float:
    """Milliseconds of one call ``fn(*args, **kwargs)``."""
    t0 = time.perf_counter()
    fn(*args, **kwargs)
    return (time.perf_counter() - t0) * 1e3


def _timed(fn, times: list):
    """``fn``, appending the milliseconds of each call to ``times``."""

    def call(*args, **kwargs):
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        times.append((time.perf_counter() - t0) * 1e3)
        return out

    return call


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--checkpoint", help="model.pt (default: bundled)")
    ap.add_argument("--segmenter", help="segmenter checkpoint (default: bundled)")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--objects", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    est = Estimator.from_checkpoint(args.checkpoint, device=args.device)
    seg = BuiltinFrameSegmenter(args.segmenter, device=args.device)
    gt = GtSegmenter()
    with tempfile.TemporaryDirectory() as tmp:
        generate(
            GenerateConfig(out=tmp, split="test", frames=4 * (args.frames + 2), seed=7),
            workers=1,
            progress=False,
        )
        ds = NocsDataset(tmp, "test")
        records = [r for r in ds if len(r.class_ids) >= args.objects][: args.frames + 2]
    if len(records) < 3:
        raise SystemExit(f"too few generated frames with {args.objects} objects")
    rows = {
        k: []
        for k in ("segment", "estimate", "icp", "table", "box", "single", "total", "total_no_fit")
    }
    ends_ms = []  # each end network answer the default pipeline (t_default) asks for
    est.end_network.turn_logit = _timed(est.end_network.turn_logit, ends_ms)
    lay_ms = []  # each ICP laying a bottle or can on its end
    estimator_module.lay_on_end = _timed(estimator_module.lay_on_end, lay_ms)
    fits_ms = []  # each shape fit (of a camera or laptop) it makes
    estimator_module.fit_shape = _timed(estimator_module.fit_shape, fits_ms)
    handles_ms = []  # each handle turn of a mug it makes
    estimator_module.face_handle = _timed(estimator_module.face_handle, handles_ms)
    for i, rec in enumerate(records):
        dets = gt(rec)[: args.objects]
        img = (rec.color, rec.depth, rec.intrinsics.K)
        t_seg = _ms(seg, rec)
        # the network alone; refine="auto" adds the ICP row's cost per refined object
        alone = Pipeline.network()
        t_est = _ms(est.predict, *img, detections=dets, pipeline=alone)
        t_icp = _ms(est.predict, *img, detections=dets, pipeline=alone.replace(refine="icp"))
        t_table = _ms(est.predict, *img, detections=dets, pipeline=alone.replace(table="level"))
        t_box = _ms(est.predict, *img, detections=dets, pipeline=alone.replace(box="grow"))
        t_default = _ms(est.predict, *img, detections=dets, pipeline=Pipeline(refine="none"))
        no_fit = Pipeline(refine="none", shape="network")
        t_no_fit = _ms(est.predict, *img, detections=dets, pipeline=no_fit)
        singles = [_ms(est.predict, *img, detections=[d], pipeline=alone) for d in dets]
        if i < 2:
            for times in (ends_ms, lay_ms, handles_ms, fits_ms):
                times.clear()  # warm-up
            continue
        rows["segment"].append(t_seg)
        rows["estimate"].append(t_est)
        rows["icp"].append(t_icp - t_est)
        rows["table"].append(t_table - t_est)
        rows["box"].append(t_box - t_est)
        rows["single"].append(statistics.median(singles))
        rows["total"].append(t_seg + t_default)
        rows["total_no_fit"].append(t_seg + t_no_fit)
    med = {k: statistics.median(v) for k, v in rows.items()}
    n = args.objects
    print(
        f"machine: {platform.processor() or platform.machine()}, {args.threads} threads, "
        f"device {args.device}, torch {torch.__version__}; {len(rows['total'])} frames of "
        f"{n} objects (640x480)"
    )
    print("| step | median |")
    print("|---|---:|")
    print(f"| builtin segmenter, per frame | {med['segment']:.1f} ms |")
    print(f"| estimator, {n} objects batched, per frame | {med['estimate']:.1f} ms |")
    print(f"| estimator, per object (batched) | {med['estimate'] / n:.1f} ms |")
    print(f"| estimator, per object (batch 1) | {med['single']:.1f} ms |")
    print(f"| ICP refinement, per object | {med['icp'] / n:.1f} ms |")
    if fits_ms:
        print(
            f"| shape fit, per camera or laptop ({len(fits_ms)} fitted) | "
            f"{statistics.median(fits_ms):.1f} ms |"
        )
    print(f"| table snap (`level`: rest poses only), per frame | {med['table']:.1f} ms |")
    if ends_ms:
        print(
            f"| end network, per lying bottle, can or mug ({len(ends_ms)} asked) | "
            f"{statistics.median(ends_ms):.1f} ms |"
        )
    if lay_ms:
        print(
            f"| ICP on the chosen end, per lying bottle or can ({len(lay_ms)} laid) | "
            f"{statistics.median(lay_ms):.1f} ms |"
        )
    if handles_ms:
        print(
            f"| handle turn, per mug ({len(handles_ms)} checked) | "
            f"{statistics.median(handles_ms):.1f} ms |"
        )
    print(f"| box growing, per object | {med['box'] / n:.1f} ms |")
    for key, name in (("total", ""), ("total_no_fit", ", without the shape fit")):
        print(
            f"| segment + estimate{name}, per frame | {med[key]:.1f} ms "
            f"({1e3 / med[key]:.1f} frames/s) |"
        )


if __name__ == "__main__":
    main()

"""Inference latency on CPU (and CUDA when present), per backend: segmentation, the network
per object and per frame, ICP, the shape fit, the table snap, the box growing, and
frames/s end to end.

    python benchmarks/bench_infer.py [--checkpoint MODEL] [--segmenter CKPT] [--frames 20]
        [--objects 5] [--threads 1] [--device cpu] [--backends torch,onnx] [--votes N]

Frames are generated on the fly (test split, unseen instances) with exactly ``--objects``
annotated objects each where the scene allows it. Per frame and backend (the backends
alternate frame by frame, so that both see the same machine): the builtin segmenter on the
full 640x480 frame, then the estimator on the ground-truth masks of the frame's objects
(so every frame has the same object count), then ICP, then the shape fit (each call of
:func:`~cass.inference.shape_fit.fit_shape` that the default pipeline makes on cameras and
laptops, timed on its own), then the table snap (``level``: plane fit and rest-pose turns;
``snap`` adds the end network's answer for each lying bottle, can and mug, the ICP that
lays a bottle or can on its end and the handle turn of mugs, each call timed on its own),
then the box growing. Medians over ``--frames`` frames after 2 warm-up frames. "per object
(batch 1)" runs each object alone; "segment + estimate" is the default pipeline without
ICP, and once more without the shape fit. The shape fit's decoder runs in torch under both
backends.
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
from cass.threads import set_threads

STEPS = ("segment", "estimate", "icp", "table", "box", "single", "total", "total_no_fit")


def _ms(fn, *args, **kwargs) -> float:
    """Milliseconds of one call ``fn(*args, **kwargs)``."""
    t0 = time.perf_counter()
    fn(*args, **kwargs)
    return (time.perf_counter() - t0) * 1e3


class Calls:
    """The milliseconds of each call of some functions, by name, while one backend runs."""

    def __init__(self):
        self.times: dict[str, list[float]] = {}
        self.active: dict[str, list[float]] | None = None

    def wrap(self, fn, name: str):
        self.times.setdefault(name, [])

        def call(*args, **kwargs):
            t0 = time.perf_counter()
            out = fn(*args, **kwargs)
            if self.active is not None:
                self.active[name].append((time.perf_counter() - t0) * 1e3)
            return out

        return call


def _frame_rows(est, seg, gt, rec, n_objects: int) -> dict[str, float]:
    """One frame's timings of one backend (the keys of :data:`STEPS`)."""
    dets = gt(rec)[:n_objects]
    img = (rec.color, rec.depth, rec.intrinsics.K)
    t_seg = _ms(seg, rec)
    alone = Pipeline.network()  # the network alone
    t_est = _ms(est.predict, *img, detections=dets, pipeline=alone)
    t_icp = _ms(est.predict, *img, detections=dets, pipeline=alone.replace(refine="icp"))
    t_table = _ms(est.predict, *img, detections=dets, pipeline=alone.replace(table="level"))
    t_box = _ms(est.predict, *img, detections=dets, pipeline=alone.replace(box="grow"))
    t_default = _ms(est.predict, *img, detections=dets, pipeline=Pipeline(refine="none"))
    no_fit = Pipeline(refine="none", shape="network")
    t_no_fit = _ms(est.predict, *img, detections=dets, pipeline=no_fit)
    singles = [_ms(est.predict, *img, detections=[d], pipeline=alone) for d in dets]
    return {
        "segment": t_seg,
        "estimate": t_est,
        "icp": t_icp - t_est,
        "table": t_table - t_est,
        "box": t_box - t_est,
        "single": statistics.median(singles),
        "total": t_seg + t_default,
        "total_no_fit": t_seg + t_no_fit,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--checkpoint", help="model.pt (default: bundled)")
    ap.add_argument("--segmenter", help="segmenter checkpoint (default: bundled)")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--objects", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--backends", default="torch,onnx", help="comma-separated: torch, onnx")
    ap.add_argument("--votes", type=int, help="the estimator's votes (default: its default)")
    args = ap.parse_args()
    set_threads(args.threads)
    backends = [b for b in args.backends.split(",") if b]
    calls = Calls()
    # each call the pipelines make of these, per backend
    for module_fn in ("lay_on_end", "fit_shape", "face_handle"):
        setattr(
            estimator_module, module_fn, calls.wrap(getattr(estimator_module, module_fn), module_fn)
        )
    runs = {}
    for backend in backends:
        est = Estimator.from_checkpoint(
            args.checkpoint, device=args.device, votes=args.votes, backend=backend
        )
        est.end_network.turn_logit = calls.wrap(est.end_network.turn_logit, "turn_logit")
        seg = BuiltinFrameSegmenter(args.segmenter, device=args.device, backend=backend)
        runs[backend] = (est, seg)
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
    rows = {b: {k: [] for k in STEPS} for b in backends}
    per_call = {b: {k: [] for k in calls.times} for b in backends}
    for i, rec in enumerate(records):
        for backend, (est, seg) in runs.items():
            calls.active = per_call[backend] if i >= 2 else None  # 2 warm-up frames
            frame = _frame_rows(est, seg, gt, rec, args.objects)
            if i >= 2:
                for k, v in frame.items():
                    rows[backend][k].append(v)
    calls.active = None
    med = {b: {k: statistics.median(v) for k, v in rows[b].items()} for b in backends}
    n = args.objects
    print(
        f"machine: {platform.processor() or platform.machine()}, {args.threads} threads, "
        f"device {args.device}, torch {torch.__version__}"
        + (f", onnxruntime {_ort_version()}" if "onnx" in backends else "")
        + f"; {len(rows[backends[0]]['total'])} frames of {n} objects (640x480), votes "
        f"{runs[backends[0]][0].votes}"
    )
    print("| step | " + " | ".join(backends) + " |")
    print("|---|" + "---:|" * len(backends))

    def row(name: str, values: list[float], fps: bool = False) -> None:
        cells = [f"{v:.1f} ms" + (f" ({1e3 / v:.1f} frames/s)" if fps else "") for v in values]
        print(f"| {name} | " + " | ".join(cells) + " |")

    def step(name: str, key: str, scale: float = 1.0, fps: bool = False) -> None:
        row(name, [med[b][key] / scale for b in backends], fps)

    def each_call(name: str, key: str) -> None:
        counts = [len(per_call[b][key]) for b in backends]
        if all(counts):
            row(
                f"{name} ({counts[0]} calls)",
                [statistics.median(per_call[b][key]) for b in backends],
            )

    step("builtin segmenter, per frame", "segment")
    step(f"estimator, {n} objects batched, per frame", "estimate")
    step("estimator, per object (batched)", "estimate", n)
    step("estimator, per object (batch 1)", "single")
    step("ICP refinement, per object", "icp", n)
    each_call("shape fit, per camera or laptop", "fit_shape")
    step("table snap (`level`: rest poses only), per frame", "table")
    each_call("end network, per lying bottle, can or mug", "turn_logit")
    each_call("ICP on the chosen end, per lying bottle or can", "lay_on_end")
    each_call("handle turn, per mug", "face_handle")
    step("box growing, per object", "box", n)
    step("segment + estimate, default pipeline, per frame", "total", fps=True)
    step("the same without the shape fit (`--shape network`)", "total_no_fit", fps=True)
    if len(backends) == 2:
        a, b = backends
        ratio = med[a]["total"] / med[b]["total"]
        print(f"\n{b} against {a}, default pipeline: {ratio:.2f}x the frames/s")


def _ort_version() -> str:
    import onnxruntime

    return onnxruntime.__version__


if __name__ == "__main__":
    main()

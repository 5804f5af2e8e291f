"""Frames/s of the tracker against per-frame estimation, in one run, on the same frames.

    python benchmarks/bench_track.py DATA [--split test] [--sequences 3] [--threads 1]

For each of the first ``--sequences`` sequences of a ``cass generate --video`` split, in
turn: per-frame estimation over all its frames (the builtin segmenter, then
``Estimator.predict`` with the default pipeline: what ``cass infer --segmenter builtin``
does per frame), then the tracker over the same frames (``Tracker`` with its defaults: what
``cass track`` does). Reading the frames is not timed. Alternating per sequence keeps a
change of machine load from favouring one side. Prints a Markdown table and the ratio.
"""

from __future__ import annotations

import argparse
import platform
import time
from collections import defaultdict

import torch

from cass.datasets.reader import NocsDataset
from cass.inference.estimator import Estimator
from cass.inference.segmenters import BuiltinFrameSegmenter
from cass.tracking import Tracker


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data")
    ap.add_argument("--split", default="test")
    ap.add_argument("--sequences", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    estimator = Estimator.from_checkpoint(None, device="cpu")
    segmenter = BuiltinFrameSegmenter()
    dataset = NocsDataset(args.data, args.split)
    seqs = defaultdict(list)
    for ref in dataset.frames:
        seqs[ref.scene].append(ref)
    names = sorted(seqs)[: args.sequences]
    tracker = Tracker(estimator, segmenter.segmenter)
    spent = {"per-frame estimation": 0.0, "tracker": 0.0}
    frames = objects = 0
    for name in names:
        records = [dataset.load(r) for r in sorted(seqs[name], key=lambda r: r.frame)]
        t0 = time.perf_counter()
        for rec in records:
            estimator.predict(rec.color, rec.depth, rec.intrinsics, detections=segmenter(rec))
        spent["per-frame estimation"] += time.perf_counter() - t0
        tracker.reset()
        t0 = time.perf_counter()
        for rec in records:
            tracker.update(rec.color, rec.depth, rec.intrinsics)
        spent["tracker"] += time.perf_counter() - t0
        frames += len(records)
        objects += sum(len(r.class_ids) for r in records)
    print(
        f"{platform.processor() or platform.machine()}, torch {torch.__version__}, "
        f"{args.threads} thread(s); {len(names)} sequences, {frames} frames, "
        f"{objects / frames:.1f} annotated objects per frame"
    )
    print("| method | ms per frame | frames/s |\n|---|---:|---:|")
    for k, s in spent.items():
        print(f"| {k} | {1e3 * s / frames:.1f} | {frames / s:.2f} |")
    ratio = spent["per-frame estimation"] / spent["tracker"]
    print(f"tracker / per-frame estimation: {ratio:.2f}x the frames/s")


if __name__ == "__main__":
    main()

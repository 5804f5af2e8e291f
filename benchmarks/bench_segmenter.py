"""Two segmenter files timed against each other, alternating frame by frame in one process.

    python benchmarks/bench_segmenter.py A.pt B.pt [--data data/cass] [--split val]
        [--frames 100] [--threads 1]

Each frame of the split's first ``--frames`` (after 2 warm-up frames) is segmented by both
files, which goes first alternating, so that a machine whose load changes slows both alike.
Printed: each file's median milliseconds per frame and their ratio.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cass.datasets.reader import NocsDataset
from cass.segmentation.segmenter import BuiltinSegmenter
from cass.threads import set_threads

WARMUP = 2


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("first", help="segmenter.pt")
    ap.add_argument("second", help="segmenter.pt")
    ap.add_argument("--data", default="data/cass")
    ap.add_argument("--split", default="val")
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    set_threads(args.threads)
    files = [args.first, args.second]
    segmenters = [BuiltinSegmenter.from_checkpoint(f) for f in files]
    dataset = NocsDataset(args.data, args.split)
    times: list[list[float]] = [[], []]
    for i in range(min(args.frames + WARMUP, len(dataset))):
        record = dataset[i]
        for k in (0, 1) if i % 2 == 0 else (1, 0):
            t0 = time.perf_counter()
            segmenters[k](record.color, record.depth, K=record.intrinsics.K)
            if i >= WARMUP:
                times[k].append((time.perf_counter() - t0) * 1000)
    medians = [float(np.median(t)) for t in times]
    for f, m, t in zip(files, medians, times, strict=True):
        print(f"{f}: median {m:.1f} ms per frame over {len(t)} frames")
    print(f"second / first: {medians[1] / medians[0]:.3f}")


if __name__ == "__main__":
    main()

"""Time ``cass.evaluation`` against a naive re-implementation of the NOCS reference loops.

Generates a REAL275-sized set of synthetic result pickles (2,754 frames, about five objects
each, noisy detections; :mod:`cass.evaluation.synthetic`) in a temporary folder, then times,
from the folder of pickles to the AP arrays:

- ``fast``: :class:`cass.evaluation.NocsEvaluator` (legacy IoU, the SPD grid);
- ``naive``: the per-threshold loops of the published reference evaluation
  (``tests/test_evaluation_naive.py``, which the test-suite holds bit-for-bit equal to the
  fast evaluator).

It checks that both give identical APs (every class, every threshold, to the last bit) and
prints the medians, the speed ratio measured in this run, and a Markdown snippet.

Usage (from the repository root)::

    python benchmarks/bench_evaluate.py                      # full size, ~5 min
    python benchmarks/bench_evaluate.py --frames 300         # a quick look
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import pickle
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cass.evaluation import NocsEvaluator, load_results, write_synthetic_results
from cass.evaluation.io import find_result_files

ROOT = Path(__file__).resolve().parents[1]
NAIVE_PATH = ROOT / "tests" / "test_evaluation_naive.py"


def load_naive():
    """Import the naive reference from the tests folder by its path."""
    spec = importlib.util.spec_from_file_location("cass_naive_reference", NAIVE_PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run_fast(directory: Path, shift_max: float):
    ev = NocsEvaluator(iou_mode="legacy", shift_max=shift_max)
    for frame in load_results(directory):
        ev.process(frame)
    return ev.evaluate()


def run_naive(naive, directory: Path, shift_max: float):
    records = []
    for path in find_result_files(directory):
        with open(path, "rb") as f:
            records.append(pickle.load(f))
    degrees = list(range(61))
    shifts = [i / 2 for i in range(int(2 * shift_max) + 1)]
    ious = [i / 100 for i in range(101)]
    iou_aps, pose_aps = naive.naive_compute_map(records, degrees, shifts, ious)
    return iou_aps[1:-1], pose_aps[1:-1], iou_aps[-1], pose_aps[-1]


def timed(fn, repeats: int):
    times, result = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return times, result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2754, help="frames (REAL275 test: 2754)")
    parser.add_argument("--objects", type=float, default=5.0, help="mean objects per frame")
    parser.add_argument("--repeats", type=int, default=5, help="runs of the fast evaluator")
    parser.add_argument("--naive-repeats", type=int, default=1, help="runs of the naive one")
    parser.add_argument("--shift-max", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    naive = load_naive()
    with tempfile.TemporaryDirectory(prefix="cass-bench-eval-") as tmp:
        directory = Path(tmp)
        t0 = time.perf_counter()
        write_synthetic_results(
            directory, args.frames, seed=args.seed, objects_per_frame=args.objects
        )
        n_files = len(find_result_files(directory))
        print(f"wrote {n_files} result pickles in {time.perf_counter() - t0:.1f} s", flush=True)

        fast_times, fast = timed(lambda: run_fast(directory, args.shift_max), args.repeats)
        print("fast runs (s): " + ", ".join(f"{t:.2f}" for t in fast_times), flush=True)
        naive_times, slow = timed(
            lambda: run_naive(naive, directory, args.shift_max), args.naive_repeats
        )
        print("naive runs (s): " + ", ".join(f"{t:.1f}" for t in naive_times), flush=True)

    fast_arrays = (fast.iou_ap, fast.pose_ap, fast.mean_iou_ap, fast.mean_pose_ap)
    identical = all(
        np.array_equal(a, b, equal_nan=True) for a, b in zip(fast_arrays, slow, strict=True)
    )
    n_gt = sum(fast.gt_counts.values())
    n_pred = sum(fast.pred_counts.values())
    fast_med = statistics.median(fast_times)
    naive_med = statistics.median(naive_times)
    ratio = naive_med / fast_med
    print()
    print(f"set: {args.frames} frames, {n_gt} ground-truth objects, {n_pred} predictions")
    print(f"identical APs (all classes, all thresholds, bitwise): {identical}")
    print(f"fast  median: {fast_med:.2f} s over {len(fast_times)} runs")
    print(f"naive median: {naive_med:.1f} s over {len(naive_times)} runs")
    print(f"speed-up: {ratio:.0f}x")
    print()
    cmd = "python benchmarks/bench_evaluate.py" + (" " + " ".join(argv) if argv else "")
    if argv is None and len(sys.argv) > 1:
        cmd = "python benchmarks/bench_evaluate.py " + " ".join(sys.argv[1:])
    cpu = platform.processor() or platform.machine()
    print("Markdown:")
    print()
    print(
        f"| evaluator ({args.frames} frames, {n_gt} objects, {n_pred} detections) | median time |"
    )
    print("|---|---:|")
    print(f"| naive reference loops (NOCS/SPD `compute_mAP` style) | {naive_med:.1f} s |")
    print(f"| `cass.evaluation.NocsEvaluator` (legacy IoU) | {fast_med:.2f} s |")
    print(f"| speed-up | **{ratio:.0f}x**, identical APs: {'yes' if identical else 'NO'} |")
    print()
    print(f"Measured with `{cmd}` on {os.cpu_count()} CPU cores ({cpu}), numpy {np.__version__}.")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())

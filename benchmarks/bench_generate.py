"""Generation throughput (frames/s, 640x480, up to 6 objects) with 1 and 2 workers, and the
size on disk per frame.

    python benchmarks/bench_generate.py [--frames 120] [--repeats 3]

Each run generates a fresh split into a temporary folder; the wall time includes starting
the worker processes. Medians over the repeats; the 2-vs-1 worker ratio is from this run.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time
from pathlib import Path

from cass.datasets.generate import GenerateConfig, generate


def run_once(frames: int, workers: int, seed: int) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as tmp:
        cfg = GenerateConfig(out=str(Path(tmp) / "data"), split="train", frames=frames, seed=seed)
        t0 = time.perf_counter()
        generate(cfg, workers=workers, progress=False)
        wall = time.perf_counter() - t0
        split = Path(cfg.out) / "train"
        gts = Path(cfg.out) / "gts" / "train"
        frame_bytes = sum(p.stat().st_size for p in split.rglob("*_*.*")) + sum(
            p.stat().st_size for p in gts.glob("*.pkl")
        )
    return frames / wall, frame_bytes / frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    results = {}
    for workers in (1, 2):
        runs = [run_once(args.frames, workers, seed) for seed in range(args.repeats)]
        fps = statistics.median(r[0] for r in runs)
        size = statistics.median(r[1] for r in runs)
        results[workers] = (fps, size)
        print(
            f"workers={workers}: {fps:.1f} frames/s (median of {args.repeats} runs of "
            f"{args.frames} frames), {size / 1024:.0f} KiB/frame on disk"
        )
    print(f"2-worker / 1-worker throughput: {results[2][0] / results[1][0]:.2f}x")
    print(
        f"machine: {platform.processor() or platform.machine()}, "
        f"{__import__('os').cpu_count()} cores, Python {platform.python_version()}"
    )


if __name__ == "__main__":
    main()

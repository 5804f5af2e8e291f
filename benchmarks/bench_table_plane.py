"""The table plane's RANSAC: its triples scored on a subset of the ring's points, against
every triple scored on every point, or against another git revision's fit.

    python benchmarks/bench_table_plane.py DATA [--split val] [--frames 1000] [--threads 1]
        [--baseline REV]

On each frame the plane is fitted around the ground-truth masks twice, each three times in
turn (the fastest of the three is its time): with the default ``score_points``, and as the
reference either with every ring point scored (``score_points=sys.maxsize``) or, with
``--baseline``, by ``fit_table_plane`` of ``src/cass/inference/table.py`` at that revision.
Printed: the median time of each, their median ratio, and how far the two planes lie apart
(the angle between the normals, the difference of the offsets).
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

from cass.datasets.reader import NocsDataset
from cass.inference.table import fit_table_plane
from cass.threads import set_threads

ROOT = Path(__file__).resolve().parents[1]
TABLE = "src/cass/inference/table.py"


def _fastest(fn, repeats: int = 3):
    """``(milliseconds, result)`` of the fastest of ``repeats`` calls of ``fn``."""
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best * 1000, out


def baseline_fit(rev: str):
    """``fit_table_plane`` as :data:`TABLE` defines it at git revision ``rev``."""
    source = subprocess.run(
        ["git", "show", f"{rev}:{TABLE}"], cwd=ROOT, check=True, capture_output=True, text=True
    ).stdout
    spec = importlib.util.spec_from_loader("_baseline_table", loader=None)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    exec(compile(source, f"{rev}:{TABLE}", "exec"), module.__dict__)
    return module.fit_table_plane


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", help="dataset root")
    ap.add_argument("--split", default="val")
    ap.add_argument("--frames", type=int, default=1000, help="the split's first N frames")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--baseline", help="git revision whose fit is the reference")
    args = ap.parse_args()
    set_threads(args.threads)
    dataset = NocsDataset(args.data, args.split)
    old_fit = baseline_fit(args.baseline) if args.baseline else None
    reference_name = f"revision {args.baseline}" if args.baseline else "all points"
    times: dict[str, list[float]] = {"subset": [], "all": []}
    angles, offsets, disagree = [], [], 0
    for i in range(min(args.frames, len(dataset))):
        record = dataset[i]
        masks = [record.instance_mask(j) for j in range(len(record.instance_ids))]
        if not masks:
            continue
        fit = partial(fit_table_plane, record.depth, record.intrinsics.K, masks)
        if args.baseline:
            t_all, reference = _fastest(partial(old_fit, record.depth, record.intrinsics.K, masks))
        else:
            t_all, reference = _fastest(partial(fit, score_points=sys.maxsize))
        t_sub, plane = _fastest(fit)
        times["all"].append(t_all)
        times["subset"].append(t_sub)
        if (plane is None) != (reference is None):
            disagree += 1
        elif plane is not None:
            cos = np.clip(plane.normal @ reference.normal, -1.0, 1.0)
            angles.append(np.degrees(np.arccos(cos)))
            offsets.append(abs(plane.offset - reference.offset) * 1000)
    a, o = np.array(angles), np.array(offsets)
    t_sub, t_all = np.array(times["subset"]), np.array(times["all"])
    print(f"{args.data} {args.split}: {len(t_sub)} frames, {len(a)} with a plane both ways")
    print(
        f"median fit: subset {np.median(t_sub):.2f} ms, {reference_name} "
        f"{np.median(t_all):.2f} ms, median ratio {np.median(t_sub / t_all):.3f}"
    )
    print(
        f"found by one only: {disagree}; angle between the normals: median {np.median(a):.3f} "
        f"deg, 99th percentile {np.percentile(a, 99):.3f}, max {a.max():.3f}, over 0.1 deg "
        f"in {int((a > 0.1).sum())}; offsets: median {np.median(o):.2f} mm, max {o.max():.2f}"
    )


if __name__ == "__main__":
    main()

"""The shape fit's cost against its gain: the default pipeline with and without it, and with
cheaper fits (fewer Adam steps, fewer decoded template points), on one split.

    python benchmarks/shape_fit_sweep.py DATA --split val --segmenter builtin \
        --out runs/shape_fit_sweep [--checkpoint MODEL] [--fits 40x256,20x128,10x128] \
        [--limit 300]

Each setting runs the split through the default pipeline (``Pipeline()``: ICP on laptops,
joint score, table snap, box growing) with ``shape="network"`` (no fit) or the fit of
cameras and laptops (``shape="auto"``) at ``STEPSxPOINTS`` of ``--fits``
(:func:`~cass.inference.shape_fit.fit_shape`'s ``steps`` and ``template_points``).
Results go to ``OUT/<setting>/results`` (resumable, as ``cass infer``). Printed per setting:
the mean row of the NOCS table (APs in %, CD in 1e-3 m^2) and the median milliseconds of one
fit, with one torch thread.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from pathlib import Path

import torch

from cass.evaluation.evaluator import evaluate
from cass.evaluation.io import load_results
from cass.inference import estimator as estimator_module
from cass.inference.pipeline import Pipeline
from cass.inference.run_split import infer_split
from cass.inference.segmenters import make_segmenter
from cass.inference.shape_fit import fit_shape

METRICS = ("IoU25", "IoU50", "IoU75", "5deg2cm", "5deg5cm", "10deg2cm", "10deg5cm", "10deg10cm")


def parse_fits(spec: str) -> list[tuple[int, int]]:
    """``"40x256,20x128"`` -> ``[(40, 256), (20, 128)]`` (steps, template points)."""
    fits = []
    for part in spec.split(","):
        steps, _, points = part.strip().partition("x")
        if not (steps.isdigit() and points.isdigit()):
            raise SystemExit(f"--fits {spec!r}: expected STEPSxPOINTS[,STEPSxPOINTS...]")
        fits.append((int(steps), int(points)))
    return fits


def timed_fit(steps: int, points: int, times: list):
    """:func:`fit_shape` with ``steps`` and ``template_points`` fixed, appending each call's
    milliseconds to ``times``."""

    def call(*args, **kwargs):
        t0 = time.perf_counter()
        out = fit_shape(*args, steps=steps, template_points=points, **kwargs)
        times.append((time.perf_counter() - t0) * 1e3)
        return out

    return call


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", help="dataset root")
    ap.add_argument("--split", default="val")
    ap.add_argument("--segmenter", default="builtin", help="gt | builtin | precomputed:DIR")
    ap.add_argument("--checkpoint", help="model.pt (default: bundled)")
    ap.add_argument("--out", required=True, help="folder for the result pickles")
    ap.add_argument("--fits", default="40x256,20x128,10x128", help="STEPSxPOINTS, comma-separated")
    ap.add_argument("--limit", type=int, help="the first LIMIT frames only")
    args = ap.parse_args()
    torch.set_num_threads(1)
    warnings.simplefilter("ignore", estimator_module.SkippedObjectWarning)  # tiny masks
    est = estimator_module.Estimator.from_checkpoint(args.checkpoint, device="cpu")
    segmenter = make_segmenter(args.segmenter, "cpu")
    settings = [None, *parse_fits(args.fits)]  # None: no fit
    print("| shape | fit ms | " + " | ".join(METRICS) + " | CD |")
    print("|---|---:|" + "---:|" * (len(METRICS) + 1))
    for fit in settings:
        times: list[float] = []
        if fit is None:
            name, steps = "network", Pipeline(shape="network")
        else:
            name, steps = f"fit_{fit[0]}x{fit[1]}", Pipeline(shape="auto")
            estimator_module.fit_shape = timed_fit(*fit, times)
        folder = Path(args.out) / name
        infer_split(
            est,
            args.data,
            args.split,
            segmenter,
            folder,
            pipeline=steps,
            limit=args.limit,
            progress=False,
        )
        estimator_module.fit_shape = fit_shape
        report = evaluate(load_results(folder / "results"))
        mean = report.metrics["mean"]
        cells = " | ".join(f"{mean[m]:.1f}" for m in METRICS)
        ms = f"{statistics.median(times):.1f}" if times else ("" if fit is None else "reused")
        recon = report.reconstruction or {}
        cd = statistics.mean(v["CD"] for v in recon.values()) * 1e3 if recon else None
        print(f"| {name} | {ms} | {cells} | {'' if cd is None else f'{cd:.2f}'} |", flush=True)


if __name__ == "__main__":
    main()

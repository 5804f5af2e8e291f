"""The box growing's two settings swept on a split: which points may grow a box, how far.

    python benchmarks/box_sweep.py DATA --split val --segmenter gt --out runs/box_sweep \
        [--checkpoint MODEL] [--near 0.01,0.02,0.04,0.06] [--percentile 1]

For each distance in ``--near`` (metres; ``inf`` = every observed point) the split is run
through the default pipeline (``refine="auto"``, joint score, table snap, ``box="grow"``)
with the estimator's :data:`~cass.inference.pipeline.BOX_NEAR_M` and
:data:`~cass.inference.pipeline.BOX_PERCENTILE` set to the values asked, and once with
``box="recon"`` as the baseline. Results go to ``OUT/<setting>/results`` (resumable, as
``cass infer``); the mean row of each NOCS table is printed (APs only, no CD).
"""

from __future__ import annotations

import argparse
import warnings
from dataclasses import replace
from pathlib import Path

import torch

from cass.evaluation.evaluator import evaluate
from cass.evaluation.io import load_results
from cass.inference import estimator as estimator_module
from cass.inference.pipeline import Pipeline
from cass.inference.run_split import infer_split
from cass.inference.segmenters import make_segmenter

METRICS = ("IoU25", "IoU50", "IoU75", "5deg2cm", "5deg5cm", "10deg2cm", "10deg5cm", "10deg10cm")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", help="dataset root")
    ap.add_argument("--split", default="val")
    ap.add_argument("--segmenter", default="gt", help="gt | builtin | precomputed:DIR")
    ap.add_argument("--checkpoint", help="model.pt (default: bundled)")
    ap.add_argument("--out", required=True, help="folder for the result pickles")
    ap.add_argument("--near", default="0.01,0.02,0.04,0.06", help="metres, comma-separated")
    ap.add_argument("--percentile", type=float, default=estimator_module.BOX_PERCENTILE)
    args = ap.parse_args()
    torch.set_num_threads(1)
    warnings.simplefilter("ignore", estimator_module.SkippedObjectWarning)  # tiny masks
    est = estimator_module.Estimator.from_checkpoint(args.checkpoint, device="cpu")
    segmenter = make_segmenter(args.segmenter, "cpu")
    settings = [("recon", None)] + [("grow", float(v)) for v in args.near.split(",")]
    print("| box | near (cm) | percentile | " + " | ".join(METRICS) + " |")
    print("|---|---:|---:|" + "---:|" * len(METRICS))
    for box, near in settings:
        name = "recon" if near is None else f"grow_{near * 100:g}cm_p{args.percentile:g}"
        if near is not None:  # the estimator reads these module constants per call
            estimator_module.BOX_NEAR_M = near
            estimator_module.BOX_PERCENTILE = args.percentile
        folder = Path(args.out) / name
        steps = Pipeline(box=box)
        infer_split(est, args.data, args.split, segmenter, folder, pipeline=steps, progress=False)
        # the box leaves the shape alone, so the slow CD/EMD is skipped
        frames = (replace(f, pred_clouds=None) for f in load_results(folder / "results"))
        mean = evaluate(frames).metrics["mean"]  # percent
        cells = " | ".join(f"{mean[m]:.1f}" for m in METRICS)
        shown = "" if near is None else f"{near * 100:g}"
        pct = "" if near is None else f"{args.percentile:g}"
        print(f"| {box} | {shown} | {pct} | {cells} |", flush=True)


if __name__ == "__main__":
    main()

"""``cass infer``: run the model over a split; ``cass evaluate`` scores the output."""

from __future__ import annotations

from cass.commands._config_args import apply_threads
from cass.commands._inference_args import (
    add_model_arguments,
    load_estimator,
    onnx_dir,
)

DESCRIPTION = """\
Estimate pose, size and shape for every frame of a NOCS-format split and write one NOCS
result pickle per frame (ground truth and predictions, with clouds for CD) to
RESULTS_DIR/results/, plus summary.json and overlay images of the first frames.
`cass evaluate RESULTS_DIR/results` then prints the metrics table. Interrupted runs
resume (frames already written are kept)."""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "infer",
        help="run the model over a dataset split, writing NOCS result pickles",
        description=DESCRIPTION,
    )
    p.add_argument("data", metavar="DATA_DIR", help="dataset root (cass tree or NOCS data root)")
    p.add_argument(
        "--split", default="test", help="test|val|train, or real_test|camera_val|... (NOCS)"
    )
    add_model_arguments(
        p,
        "gt",
        "gt (ground-truth masks), builtin[:CHECKPOINT], or precomputed:PATH (a folder of "
        "SPD / DualPoseNet Mask R-CNN result pickles)",
    )
    p.add_argument("--out", required=True, metavar="RESULTS_DIR", help="output folder")
    p.add_argument("--limit", type=int, metavar="N", help="only the first N frames")
    p.add_argument(
        "--overlays", type=int, default=4, metavar="N", help="overlay images of the first N"
    )
    p.add_argument("--evaluate", action="store_true", help="score the results when done")
    p.set_defaults(func=run)


def run(args) -> int:
    apply_threads(args.threads)
    from pathlib import Path

    from cass.errors import InputError
    from cass.inference.pipeline import Pipeline
    from cass.inference.run_split import infer_split
    from cass.inference.segmenters import make_segmenter

    if args.limit is not None and args.limit < 1:
        raise InputError(f"--limit {args.limit}: expected a positive number of frames")
    estimator = load_estimator(args)
    segmenter = make_segmenter(args.segmenter, str(estimator.device), args.backend, onnx_dir(args))
    summary = infer_split(
        estimator,
        args.data,
        args.split,
        segmenter,
        args.out,
        pipeline=Pipeline.from_args(args),
        limit=args.limit,
        overlays=args.overlays,
    )
    print(
        f"{summary['frames']} frames ({summary['frames_reused']} already done), "
        f"{summary['objects']} objects; results in {Path(args.out) / 'results'}"
    )
    if args.evaluate:
        from cass.evaluation.evaluator import evaluate
        from cass.evaluation.io import load_results

        # a model of some categories is scored on those only
        report = evaluate(load_results(Path(args.out) / "results"), class_ids=estimator.class_ids)
        report.write(Path(args.out) / "report")
        print(report.markdown(), end="")
    return 0

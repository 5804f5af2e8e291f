"""``cass evaluate``: score a folder of NOCS result pickles (ours or another method's)."""

from __future__ import annotations

import argparse
import sys

DESCRIPTION = """\
Score a directory of per-frame NOCS result pickles (results_*.pkl with gt_class_ids,
gt_RTs, gt_scales, gt_handle_visibility, pred_class_ids, pred_RTs, pred_scales,
pred_scores; optional pred_clouds/gt_clouds for CD and EMD). Prints the table papers
print (AP in percent: IoU25, IoU50, IoU75, 5°2cm, 5°5cm, 10°2cm, 10°5cm, 10°10cm per
category and mean). The default 'legacy' IoU reproduces the published NOCS evaluation
code bit for bit, so the numbers compare with papers; 'exact' is the true box IoU."""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``evaluate`` on the ``cass`` subparsers."""
    p = subparsers.add_parser(
        "evaluate",
        help="score NOCS result pickles: 3D IoU and pose AP, CD/EMD, report and plots",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("pred_dir", metavar="PRED_DIR", help="folder of results_*.pkl files")
    p.add_argument(
        "--iou-mode",
        choices=("legacy", "exact"),
        default="legacy",
        help="3D IoU: 'legacy' = the published reference computation (default), "
        "'exact' = true IoU of the camera-frame axis-aligned boxes",
    )
    p.add_argument(
        "--shift-max",
        type=float,
        default=10.0,
        metavar="CM",
        help="largest translation threshold of the 0.5 cm grid: 10 (SPD and most papers, "
        "default) or 15 (the CASS release)",
    )
    p.add_argument(
        "--no-matches-for-pose",
        dest="use_matches_for_pose",
        action="store_false",
        help="match poses among all predictions, not only those matched at 3D IoU 0.1",
    )
    p.add_argument(
        "--emd-points",
        type=int,
        default=500,
        metavar="N",
        help="sample size of the exact EMD (default 500)",
    )
    p.add_argument(
        "--categories",
        metavar="NAMES",
        help="score only these categories, a comma list such as 'bowl,mug' (the rest of "
        "the ground truths and predictions are dropped; default: all)",
    )
    p.add_argument(
        "--out", metavar="REPORT_DIR", help="write report.md, metrics.json and ap_curves.png"
    )
    p.add_argument("--json", metavar="FILE", help="write the metrics as JSON")
    p.add_argument(
        "--object-errors",
        action="store_true",
        help="also print per-class medians of each ground truth's rotation, translation and "
        "worst-axis size error against its best same-class prediction",
    )
    p.add_argument("--quiet", action="store_true", help="do not print the table")
    p.set_defaults(func=run)
    return p


def _progress(items, total: int, desc: str):
    try:
        from tqdm import tqdm
    except ImportError:
        return items
    return tqdm(items, total=total, desc=desc, unit="file", disable=None, file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    """Run the evaluation described by the parsed arguments."""
    from cass.categories import resolve
    from cass.evaluation.evaluator import EvaluationConfig, NocsEvaluator
    from cass.evaluation.io import find_result_files, keep_classes, load_result_file
    from cass.evaluation.object_errors import median_errors, median_errors_markdown, object_errors

    class_ids = None
    if args.categories:
        class_ids = tuple(c.id for c in resolve(args.categories))
    config = EvaluationConfig(
        class_ids=class_ids,
        iou_mode=args.iou_mode,
        shift_max=args.shift_max,
        use_matches_for_pose=args.use_matches_for_pose,
        emd_points=args.emd_points,
    )
    files = find_result_files(args.pred_dir)
    evaluator = NocsEvaluator(config)
    rows = []
    for path in _progress(files, len(files), "evaluate"):
        for frame in load_result_file(path):
            evaluator.process(frame)
            if args.object_errors:
                rows += object_errors(
                    frame if class_ids is None else keep_classes(frame, class_ids)
                )
    report = evaluator.evaluate()
    if not args.quiet:
        print(report.markdown(), end="")
    if args.object_errors:
        print("\n## Per-object errors\n")
        print(median_errors_markdown(median_errors(rows)), end="")
    if args.out:
        written = report.write(args.out)
        print(f"report written to {written['markdown'].parent}", file=sys.stderr)
    if args.json:
        report.write_json(args.json)
    return 0

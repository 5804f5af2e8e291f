"""NOCS evaluation: 3D IoU / pose AP (legacy and exact), reconstruction metrics, reports.

Independent of the model (numpy, scipy, matplotlib only). Typical use::

    from cass.evaluation import NocsEvaluator, load_results

    ev = NocsEvaluator(iou_mode="legacy", shift_max=10)
    for frame in load_results("results/eval_real"):   # folder of results_*.pkl
        ev.process(frame)
    report = ev.evaluate()
    print(report.markdown())
    report.write("report_dir")                         # report.md, metrics.json, ap_curves.png
"""

from cass.evaluation.ap import average_precision
from cass.evaluation.evaluator import (
    EvaluationConfig,
    NocsEvaluator,
    Thresholds,
    evaluate,
    threshold_grids,
)
from cass.evaluation.io import (
    OPTIONAL_KEYS,
    REQUIRED_KEYS,
    FrameResult,
    find_result_files,
    load_result_file,
    load_results,
    save_result,
    validate_record,
)
from cass.evaluation.iou import symmetric_box_iou, y_turns
from cass.evaluation.matching import match_by_iou, match_by_pose, score_order
from cass.evaluation.pose_error import pose_errors, rotation_error_deg, translation_error_cm
from cass.evaluation.recon import chamfer_distance, earth_movers_distance
from cass.evaluation.report import METRICS, EvaluationReport
from cass.evaluation.synthetic import synthetic_results, write_synthetic_results

__all__ = [
    "METRICS",
    "OPTIONAL_KEYS",
    "REQUIRED_KEYS",
    "EvaluationConfig",
    "EvaluationReport",
    "FrameResult",
    "NocsEvaluator",
    "Thresholds",
    "average_precision",
    "chamfer_distance",
    "earth_movers_distance",
    "evaluate",
    "find_result_files",
    "load_result_file",
    "load_results",
    "match_by_iou",
    "match_by_pose",
    "pose_errors",
    "rotation_error_deg",
    "save_result",
    "score_order",
    "symmetric_box_iou",
    "synthetic_results",
    "threshold_grids",
    "translation_error_cm",
    "validate_record",
    "write_synthetic_results",
    "y_turns",
]

"""Arguments shared by the inference commands (``predict``, ``infer``, ``demo``)."""

from __future__ import annotations

from cass.inference.estimator import REFINE_MODES


def add_model_arguments(p, segmenter_default: str, segmenter_help: str) -> None:
    p.add_argument(
        "--checkpoint",
        metavar="MODEL",
        help="model.pt of `cass train` (default: the bundled cpu-preset model)",
    )
    p.add_argument("--segmenter", default=segmenter_default, metavar="SPEC", help=segmenter_help)
    p.add_argument(
        "--refine",
        choices=REFINE_MODES,
        default="none",
        help="ICP refinement against the observed points: rotation and translation "
        "('icp') or also scale ('icp-scale'); default none",
    )
    p.add_argument("--device", default="auto", help="auto (CUDA if available), cpu, cuda, ...")

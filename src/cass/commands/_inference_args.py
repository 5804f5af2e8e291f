"""Arguments shared by the inference commands (``predict``, ``infer``, ``demo``)."""

from __future__ import annotations

from cass.inference.pipeline import (
    BOX_HELP,
    BOX_MODES,
    ENDS_HELP,
    ENDS_MODES,
    REFINE_HELP,
    SCORE_HELP,
    SCORE_MODES,
    SHAPE_HELP,
    TABLE_HELP,
    TABLE_MODES,
    Pipeline,
)


def add_model_arguments(p, segmenter_default: str, segmenter_help: str) -> None:
    p.add_argument(
        "--checkpoint",
        metavar="MODEL",
        help="model.pt of `cass train` (default: the bundled cpu-preset model)",
    )
    p.add_argument("--segmenter", default=segmenter_default, metavar="SPEC", help=segmenter_help)
    add_end_network_argument(p)
    add_votes_argument(p)
    add_pipeline_arguments(p)
    add_runtime_arguments(p)


def add_votes_argument(p) -> None:
    p.add_argument(
        "--votes",
        type=int,
        metavar="N",
        help="the dense pose head votes at N of each object's observed points: fewer is "
        "faster and a little less accurate (default 0: every point; docs/results.md)",
    )


def add_runtime_arguments(p) -> None:
    """``--device``, ``--threads``, ``--backend`` and ``--onnx``: where and how the networks run."""
    p.add_argument("--device", default="auto", help="auto (CUDA if available), cpu, cuda, ...")
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        metavar="N",
        help="CPU threads of torch, onnxruntime and numpy's BLAS (default 1: faster than 2 "
        "for these small networks on a 2-core CPU; docs/results.md)",
    )
    p.add_argument(
        "--backend",
        default="torch",
        choices=("torch", "onnx"),
        help="run the networks with torch (default) or onnxruntime (pip install 'cass[onnx]'; "
        "graphs of --onnx, else exported to ~/.cache/cass on first use)",
    )
    p.add_argument(
        "--onnx",
        metavar="DIR",
        help="with --backend onnx: the graphs of `cass export --format onnx --out DIR`",
    )


def load_estimator(args):
    """The :class:`~cass.inference.estimator.Estimator` of ``--checkpoint``, ``--device``,
    ``--ends``, ``--end-network``, ``--votes``, ``--backend`` and ``--onnx``."""
    from cass.inference.estimator import Estimator

    return Estimator.from_checkpoint(
        args.checkpoint,
        device=args.device,
        end_network=end_network_choice(args),
        votes=args.votes,
        backend=args.backend,
        onnx_dir=onnx_dir(args),
    )


def onnx_dir(args) -> str | None:
    """``--onnx``, refused without ``--backend onnx``."""
    from cass.errors import InputError

    if args.onnx and args.backend != "onnx":
        raise InputError(f"--onnx {args.onnx}: only used with --backend onnx")
    return args.onnx


def add_end_network_argument(p) -> None:
    p.add_argument(
        "--end-network",
        metavar="ENDS",
        help="ends.pt of `cass train-ends` for --ends network (default: the bundled one)",
    )


def add_pipeline_arguments(p) -> None:
    """``--refine``, ``--shape``, ``--score``, ``--table``, ``--box`` and ``--ends``: what the
    estimator does after the network."""
    d = Pipeline()
    p.add_argument("--refine", default=d.refine, metavar="MODE[:CATEGORIES]", help=REFINE_HELP)
    p.add_argument("--shape", default=d.shape, metavar="MODE[:CATEGORIES]", help=SHAPE_HELP)
    p.add_argument("--score", default="auto", choices=("auto", *SCORE_MODES), help=SCORE_HELP)
    p.add_argument("--table", default=d.table, choices=TABLE_MODES, help=TABLE_HELP)
    p.add_argument("--box", default=d.box, choices=BOX_MODES, help=BOX_HELP)
    p.add_argument("--ends", default=d.ends, choices=("auto", *ENDS_MODES), help=ENDS_HELP)


def end_network_choice(args) -> str | bool:
    """``Estimator.from_checkpoint``'s ``end_network`` for ``--ends`` and ``--end-network``:
    none for ``--ends depth`` (refusing an ``--end-network`` it would not use), else the
    given file or the bundled one."""
    from cass.errors import InputError

    if args.ends == "depth":
        if args.end_network:
            raise InputError(f"--end-network {args.end_network}: not used with --ends depth")
        return False
    return args.end_network or True

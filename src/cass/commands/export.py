"""``cass export``: the networks of the default pipeline as ONNX graphs."""

from __future__ import annotations

from cass.commands._inference_args import add_end_network_argument, add_votes_argument

DESCRIPTION = """\
Write every network the default pipeline runs (the pose network, the end network, the
builtin segmenter's 2D and category networks) as ONNX graphs, each KIND.onnx with a
KIND.json that records the weights it came from (their SHA-256) and the file they were
loaded from. `cass predict|infer|demo --backend onnx --onnx DIR` then runs them with
onnxruntime, and refuses graphs exported from other weights. Needs onnxruntime
(pip install 'cass[onnx]'), which checks each graph against torch."""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "export",
        help="export the networks as ONNX graphs for --backend onnx",
        description=DESCRIPTION,
    )
    p.add_argument("--format", default="onnx", choices=("onnx",), help="default onnx")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--checkpoint", metavar="MODEL", help="model.pt (default: the bundled one)")
    p.add_argument(
        "--segmenter",
        default="builtin",
        metavar="SPEC",
        help="builtin (default: the bundled segmenter), builtin:CHECKPOINT, or none",
    )
    add_end_network_argument(p)
    p.add_argument("--no-ends", action="store_true", help="leave the end network out")
    add_votes_argument(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from cass.errors import InputError
    from cass.inference.estimator import Estimator
    from cass.onnx import export_onnx
    from cass.segmentation import BuiltinSegmenter

    kind, _, path = args.segmenter.partition(":")
    if kind not in ("builtin", "none") or (kind == "none" and path):
        raise InputError(
            f"--segmenter {args.segmenter!r}: expected builtin, builtin:CHECKPOINT or none"
        )
    if args.no_ends and args.end_network:
        raise InputError(f"--end-network {args.end_network}: not used with --no-ends")
    estimator = Estimator.from_checkpoint(
        args.checkpoint,
        device="cpu",
        end_network=False if args.no_ends else (args.end_network or True),
        votes=args.votes,
    )
    segmenter = None
    if kind == "builtin":
        if not path:
            from cass.pretrained import segmenter_path

            path = segmenter_path()
        segmenter = BuiltinSegmenter.from_checkpoint(path)
    for record in export_onnx(args.out, estimator=estimator, segmenter=segmenter):
        print(
            f"{args.out}/{record['file']}: {record['kind']} network of {record['source']} "
            f"(weights sha256 {record['weights_sha256'][:12]}, onnxruntime within "
            f"{record['checked_max_abs_diff']:.1e} of torch)"
        )
    return 0

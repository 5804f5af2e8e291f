"""``cass demo``: the bundled model on a few fresh test scenes of unseen instances."""

from __future__ import annotations

from cass.commands._config_args import apply_threads
from cass.commands._inference_args import (
    add_end_network_argument,
    add_pipeline_arguments,
    add_runtime_arguments,
    add_votes_argument,
    end_network_choice,
    onnx_dir,
)

DESCRIPTION = """\
Generate a few test frames (instances never seen in training), run the bundled model with
the builtin segmenter and with ground-truth masks, print each object's errors and the
NOCS metrics table, and write overlay images (projected 3D boxes, axes, labels)."""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="the bundled model on fresh test scenes: errors, metrics, overlays",
        description=DESCRIPTION,
    )
    p.add_argument("--out", default="outputs/demo", metavar="DIR", help="default outputs/demo")
    p.add_argument("--frames", type=int, default=4, metavar="N", help="test frames (default 4)")
    p.add_argument("--seed", type=int, default=2026, help="scene seed (default 2026)")
    p.add_argument("--checkpoint", metavar="MODEL", help="model.pt (default: the bundled one)")
    p.add_argument(
        "--segmenters",
        default="builtin,gt",
        metavar="LIST",
        help="comma-separated: builtin, builtin:CKPT, gt (default builtin,gt)",
    )
    add_end_network_argument(p)
    add_votes_argument(p)
    add_pipeline_arguments(p)
    add_runtime_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    apply_threads(args.threads)
    from cass.errors import InputError
    from cass.inference.demo import format_object_errors, run_demo
    from cass.inference.pipeline import Pipeline

    if args.frames < 1:
        raise InputError(f"--frames {args.frames}: expected at least 1")
    specs = tuple(s for s in args.segmenters.split(",") if s)
    runs = run_demo(
        args.out,
        args.frames,
        args.seed,
        args.checkpoint,
        specs,
        Pipeline.from_args(args),
        args.device,
        end_network=end_network_choice(args),
        votes=args.votes,
        backend=args.backend,
        onnx_dir=onnx_dir(args),
    )
    for name, run_ in runs.items():
        print(f"\n## segmenter: {name}\n")
        print(format_object_errors(run_["objects"]))
        print()
        print(run_["report"].markdown(), end="")
        print(f"\noverlays: {run_['sheet']} (one PNG per frame next to it)")
    return 0

"""``cass generate``: synthesise NOCS-format RGB-D frames with perfect ground truth."""

from __future__ import annotations

from cass.errors import InputError


def _shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise InputError(f"--shard {text!r}: expected i/n, e.g. 0/4") from None
    return i, n


def add_parser(sub) -> None:
    p = sub.add_parser(
        "generate", help="render a split of synthetic NOCS-format frames", description=__doc__
    )
    p.add_argument("--out", required=True, help="dataset root (created; resumed if it exists)")
    p.add_argument(
        "--split",
        default="train",
        choices=["train", "val", "test"],
        help="instance pools are disjoint: test holds unseen instances",
    )
    p.add_argument("--frames", type=int, default=100, help="frames in the split")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1, help="parallel rendering processes")
    p.add_argument("--shard", default="0/1", help="i/n: render the scenes s with s %% n == i")
    p.add_argument("--categories", default="all", help="comma-separated names or 'all'")
    p.add_argument(
        "--frames-per-scene",
        type=int,
        default=None,
        help="viewpoints per scene (default 5), or the sequence length with --video (60)",
    )
    p.add_argument(
        "--video",
        action="store_true",
        help="each scene one continuous 30 Hz sequence along a smooth hand-held camera path",
    )
    p.add_argument(
        "--moved",
        type=float,
        default=0.0,
        metavar="SHARE",
        help="with --video: the share of sequences in which one object is pushed across the "
        "table (default 0)",
    )
    p.add_argument(
        "--instances",
        type=int,
        default=0,
        help="instances per category in the split's pool (0: train 200, val/test 20)",
    )
    p.add_argument("--points", type=int, default=500, help="points per canonical model cloud")
    p.add_argument(
        "--intrinsics", default="camera", help="'camera', 'real' or 'fx,fy,cx,cy' (OpenCV)"
    )
    p.add_argument("--size", default="640x480", help="image WxH")
    p.add_argument(
        "--models",
        default="",
        help="folder of your own meshes (ShapeNetCore layout, <category>/*.obj, "
        "NOCS *_norm.obj); its categories replace the procedural shapes",
    )
    p.add_argument("--no-noise", action="store_true", help="perfect depth and colour")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from cass.datasets.generate import GenerateConfig, generate
    from cass.geometry.projection import Intrinsics

    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise InputError(f"--size {args.size!r}: expected WxH, e.g. 640x480") from None
    if w < 16 or h < 16:
        raise InputError(f"--size {args.size!r}: at least 16x16")
    cfg = GenerateConfig(
        out=args.out,
        split=args.split,
        frames=args.frames,
        seed=args.seed,
        categories=args.categories,
        frames_per_scene=(
            args.frames_per_scene
            if args.frames_per_scene is not None
            else (60 if args.video else 5)
        ),
        instances=args.instances,
        points=args.points,
        noise=not args.no_noise,
        intrinsics=Intrinsics.parse(args.intrinsics, w, h),
        models=args.models,
        video=args.video,
        moved=args.moved,
    )
    stats = generate(cfg, workers=args.workers, shard=_shard(args.shard), progress=not args.quiet)
    print(
        f"{args.out}/{args.split}: {stats['frames']} frames in shard {args.shard} "
        f"({stats['written']} written, {stats['skipped']} already complete)"
    )
    return 0

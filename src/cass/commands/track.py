"""``cass track``: follow the objects of RGB-D video sequences, with stable track ids."""

from __future__ import annotations

from cass.commands._config_args import apply_threads
from cass.commands._inference_args import add_model_arguments, load_estimator, onnx_dir

DESCRIPTION = """\
Track the objects of every sequence (scene) of a NOCS-format split, as `cass generate --video`
writes them: one NOCS result pickle per frame under OUT/results/ (`cass evaluate OUT/results`
scores it) and OUT/tracking.json / tracking.md with the tracking metrics (5deg5cm, errors,
IoU25, identity switches, jitter, frames/s; per sequence and per class). Or, with --rgb and
--depth, track one's own sequence: per-frame JSON and overlay images (and a GIF with --gif,
an MP4 video with --mp4).
Method and measured results: docs/tracking.md."""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "track",
        help="track objects over RGB-D video (a split's sequences or your own frames)",
        description=DESCRIPTION,
    )
    p.add_argument("data", nargs="?", metavar="DATA_DIR", help="dataset root (cass tree)")
    p.add_argument("--split", default="test", help="the split whose scenes are the sequences")
    p.add_argument("--rgb", metavar="GLOB", help="your own colour frames, e.g. 'dir/*_color.png'")
    p.add_argument("--depth", metavar="GLOB", help="their registered depth, e.g. 'dir/*_depth.png'")
    p.add_argument("--intrinsics", metavar="K", help="with --rgb: 'fx,fy,cx,cy', 'camera', 'real'")
    p.add_argument(
        "--depth-scale",
        type=float,
        default=0.001,
        metavar="S",
        help="with --rgb: metres per stored depth unit (default 0.001: millimetres)",
    )
    p.add_argument("--gif", action="store_true", help="with --rgb: also write overlays.gif")
    p.add_argument("--mp4", action="store_true", help="with --rgb: also write overlays.mp4")
    p.add_argument(
        "--metrics-of",
        metavar="RESULTS",
        help="only score a folder of result pickles with the tracking metrics (e.g. `cass "
        "infer`'s per-frame results, whose scenes are sequences) into OUT",
    )
    add_model_arguments(
        p, "builtin", "builtin[:CHECKPOINT] (default) or gt (ground-truth masks; a split only)"
    )
    p.add_argument(
        "--init",
        default="estimator",
        choices=("estimator", "gt-noise"),
        help="start tracks from the segmenter and network (default), or from the first "
        "frame's ground truth with --init-noise (the 6-PACK / CAPTRA / BundleTrack protocol)",
    )
    p.add_argument(
        "--init-noise",
        default="5,2",
        metavar="DEG,CM",
        help="with --init gt-noise: largest rotation (degrees) and shift (cm) of the noise",
    )
    p.add_argument(
        "--detect-every",
        type=int,
        default=5,
        metavar="K",
        help="run the segmenter (and re-estimate the tracks) every K frames",
    )
    p.add_argument(
        "--no-refresh",
        action="store_true",
        help="run the network only for new and lost tracks, not at every detection round",
    )
    p.add_argument(
        "--no-refresh-shape",
        action="store_true",
        help="refreshes skip the shape fit (faster; it then runs for new and lost tracks only)",
    )
    p.add_argument("--limit", type=int, metavar="N", help="only the first N sequences")
    p.add_argument(
        "--overlays",
        type=int,
        default=0,
        metavar="N",
        help="overlay images of the first N frames of each sequence",
    )
    p.add_argument("--out", required=True, metavar="OUT", help="output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _noise(text: str) -> tuple[float, float]:
    from cass.errors import InputError

    try:
        deg, cm = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"--init-noise {text!r}: expected DEG,CM, e.g. 5,2") from None
    if deg < 0 or cm < 0:
        raise InputError(f"--init-noise {text!r}: expected non-negative values")
    return deg, cm / 100


def run(args) -> int:
    import glob
    from dataclasses import replace

    from cass.errors import InputError

    if args.detect_every < 1:
        raise InputError(f"--detect-every {args.detect_every}: must be >= 1")
    if args.limit is not None and args.limit < 1:
        raise InputError(f"--limit {args.limit}: expected a positive number of sequences")
    if args.metrics_of is not None:
        from pathlib import Path

        from cass.tracking.metrics import evaluate_folder
        from cass.tracking.run import write_reports

        report = evaluate_folder(args.metrics_of)
        report["settings"] = {"results": str(args.metrics_of)}
        write_reports(Path(args.out), report)
        _print(report["metrics"], f"{len(report['sequences'])} sequences", args.out)
        return 0
    if (args.data is None) == (args.rgb is None):
        raise InputError("give DATA_DIR (a split's sequences) or --rgb/--depth, not both")
    if args.rgb is not None and (args.depth is None or args.intrinsics is None):
        raise InputError("--rgb needs --depth and --intrinsics")
    noise = _noise(args.init_noise)
    if args.rgb is not None and (
        args.init != "estimator" or args.segmenter.partition(":")[0] != "builtin"
    ):
        raise InputError("--rgb: only --init estimator with a builtin segmenter (no ground truth)")
    apply_threads(args.threads)
    from cass.inference.pipeline import Pipeline
    from cass.inference.segmenters import make_segmenter
    from cass.tracking import TrackerConfig
    from cass.tracking.run import track_images, track_split

    config = replace(
        TrackerConfig(),
        detect_every=args.detect_every,
        refresh=not args.no_refresh,
        refresh_shape=not args.no_refresh_shape,
    )
    if args.rgb is not None:
        rgb, depth = sorted(glob.glob(args.rgb)), sorted(glob.glob(args.depth))
        if not rgb:
            raise InputError(f"--rgb {args.rgb!r}: no files match")
    estimator = load_estimator(args)
    segmenter = make_segmenter(args.segmenter, str(estimator.device), args.backend, onnx_dir(args))
    if args.rgb is not None:
        pipeline = Pipeline.from_args(args)  # the Tracker resolves it
        summary = track_images(
            estimator,
            rgb,
            depth,
            args.intrinsics,
            segmenter.segmenter,
            args.out,
            config=config,
            pipeline=pipeline,
            depth_scale=args.depth_scale,
            gif=args.gif,
            mp4=args.mp4,
            progress=not args.quiet,
        )
        print(
            f"{summary['frames']} frames, {summary['tracks']} tracks, "
            f"{summary['frames_per_second']} frames/s; wrote {args.out}/ (frames/, overlays/)"
        )
        return 0
    report = track_split(
        estimator,
        args.data,
        args.split,
        segmenter,
        args.out,
        config=config,
        pipeline=Pipeline.from_args(args),
        init=args.init,
        noise=noise,
        limit=args.limit,
        overlays=args.overlays,
        progress=not args.quiet,
    )
    what = f"{report['settings']['sequences']} sequences, {report['settings']['frames']} frames"
    _print(report["metrics"], what, args.out)
    return 0


def _print(m: dict, what: str, out: str) -> None:
    print(
        f"{what}: 5deg5cm {m['5deg5cm']}%, rotation {m['rot_deg']} deg, translation "
        f"{m['trans_cm']} cm, IoU25 {m['iou25']}%, {m['id_switches']} identity switches, "
        f"{m.get('frames_per_second')} frames/s; wrote {out}/tracking.json"
    )

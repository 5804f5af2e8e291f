"""``cass predict``: poses, sizes and shapes of the objects in one RGB-D image."""

from __future__ import annotations

from cass.commands._config_args import apply_threads
from cass.commands._inference_args import (
    add_model_arguments,
    load_estimator,
    onnx_dir,
)

DESCRIPTION = """\
Estimate every object of the known categories in one RGB-D image: 6D pose, metric size
and a complete reconstructed point cloud. Writes to --out: detections.json (poses,
sizes, box corners, scores), results_predict.pkl (a NOCS result pickle), scene.ply (the
scene's point cloud with the reconstructions placed in it), overlay.png (projected 3D
boxes, axes and labels) and masks.png (instance ids)."""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "predict",
        help="6D pose, size and shape of the objects in one RGB-D image",
        description=DESCRIPTION,
    )
    p.add_argument("--rgb", required=True, metavar="IMAGE", help="colour image (PNG, JPEG)")
    p.add_argument(
        "--depth", required=True, metavar="IMAGE", help="registered depth (16-bit PNG, .npy)"
    )
    p.add_argument(
        "--intrinsics",
        required=True,
        metavar="K",
        help="'fx,fy,cx,cy' in pixels, or 'camera' / 'real' (the NOCS cameras)",
    )
    p.add_argument(
        "--depth-scale",
        type=float,
        default=0.001,
        metavar="S",
        help="metres per stored depth unit (default 0.001: millimetres)",
    )
    add_model_arguments(
        p,
        "builtin",
        "builtin (the bundled segmenter), builtin:CHECKPOINT, or precomputed:FILE.pkl (one "
        "SPD / DualPoseNet Mask R-CNN result pickle for this image)",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=run)


def _detections(spec: str, rgb, depth, K, device: str, backend: str, onnx: str | None):
    import pickle

    from cass.errors import InputError
    from cass.inference.segmenters import detections_from_pickle, make_segmenter

    kind, _, arg = spec.partition(":")
    if kind == "precomputed" and arg:
        try:
            with open(arg, "rb") as f:
                data = pickle.load(f)
        except (OSError, pickle.UnpicklingError, EOFError) as exc:
            raise InputError(f"--segmenter {spec}: cannot read {arg} ({exc})") from None
        return detections_from_pickle(data, arg, depth.shape)
    if kind == "gt":
        raise InputError("--segmenter gt needs a dataset; use `cass infer` for that")
    return make_segmenter(spec, device, backend, onnx).segmenter(rgb, depth, K=K)


def run(args) -> int:
    apply_threads(args.threads)
    from pathlib import Path

    from cass.inference import outputs
    from cass.inference.images import read_depth, read_rgb
    from cass.inference.inputs import check_frame, resolve_intrinsics
    from cass.inference.pipeline import Pipeline
    from cass.viz import write_rgb_png

    onnx = onnx_dir(args)  # a misplaced --onnx fails before any file is read
    rgb = read_rgb(args.rgb)
    depth = read_depth(args.depth, args.depth_scale)
    rgb, depth = check_frame(rgb, depth, (f"--rgb {args.rgb}", f"--depth {args.depth}"))
    intr = resolve_intrinsics(args.intrinsics, depth.shape[1], depth.shape[0])
    estimator = load_estimator(args)
    kind = args.segmenter.partition(":")[0]  # precomputed detections: ranked by their scores
    pipeline = estimator.resolve(Pipeline.from_args(args).for_segmenter(kind))
    device = str(estimator.device)
    detections = _detections(args.segmenter, rgb, depth, intr.K, device, args.backend, onnx)
    objects = estimator.predict(
        rgb,
        depth,
        intr,
        detections=detections,
        pipeline=pipeline,
        depth_name=f"--depth {args.depth} (scale {args.depth_scale:g})",
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = outputs.detections_json(
        objects,
        intrinsics=intr,
        image_size=depth.shape,
        extra={
            "rgb": str(args.rgb),
            "depth": str(args.depth),
            "checkpoint": estimator.source,
            "segmenter": args.segmenter,
            "backend": estimator.backend,
            **pipeline.settings(),
        },
    )
    outputs.write_json(out / "detections.json", report)
    from cass.evaluation.io import save_result

    save_result(out / "results_predict.pkl", outputs.nocs_result(objects, str(args.rgb)))
    outputs.write_scene_ply(out / "scene.ply", rgb, depth, intr.K, objects)
    outputs.write_mask_png(out / "masks.png", depth.shape, objects)
    write_rgb_png(out / "overlay.png", outputs.draw_overlay(rgb, intr.K, objects))
    for i, o in enumerate(objects):
        size_cm = " x ".join(f"{v * 100:.1f}" for v in o.size)
        print(
            f"{i}: {o.category:7s} score {o.score:.2f}  t = ({o.t[0]:+.3f}, {o.t[1]:+.3f}, "
            f"{o.t[2]:+.3f}) m  size {size_cm} cm"
        )
    print(f"{len(objects)} objects; wrote {out}/ (detections.json, overlay.png, scene.ply, ...)")
    return 0

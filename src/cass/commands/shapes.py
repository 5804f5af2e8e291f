"""cass shapes: export object instances as meshes and/or canonical point clouds.

Examples::

    cass shapes --category mug --split test --n 12 --out shapes/ --sheet
    cass shapes --category all --n 4 --mesh ply --cloud npy --fps --out shapes/
    cass shapes --models ~/ShapeNetCore.v2 --category laptop --n 8 --out sn/ --sheet

Files: ``<out>/<category>/<instance>.{obj,ply}`` (mesh with vertex colours),
``<out>/<category>/<instance>_points.{npy,ply}`` (cloud) and ``<out>/index.json`` listing
every exported instance with its seed, split, size and files. Everything is written
atomically; rerunning the same command rewrites the same bytes.
"""

from __future__ import annotations

import argparse

HELP = "export procedural or user shapes as meshes / point clouds, with a contact sheet"


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``cass shapes`` and its arguments."""
    p = subparsers.add_parser(
        "shapes",
        help=HELP,
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument(
        "--category",
        default="all",
        help="category name(s), comma separated, 'distractor', or 'all' (the six NOCS "
        "categories; default)",
    )
    p.add_argument(
        "--split",
        default="train",
        choices=("train", "val", "test", "all"),
        help="instance split (default train; 'all' with --models)",
    )
    p.add_argument("--start", type=int, default=0, help="index of the first instance in the split")
    p.add_argument("--n", type=int, default=8, help="instances per category (default 8)")
    p.add_argument(
        "--seeds",
        default=None,
        help="explicit procedural seeds, comma separated (overrides --split/--start/--n)",
    )
    p.add_argument(
        "--models",
        default=None,
        metavar="DIR",
        help="take instances from a folder of user models / ShapeNet instead",
    )
    p.add_argument(
        "--size",
        default=None,
        help="with --models: metric size of every model (metres, see --size-mode) or "
        "'random' (typical of the category); default: sizes.json, NOCS _norm.txt, "
        "random for ShapeNet, else the files' units",
    )
    p.add_argument(
        "--size-mode",
        default="longest",
        choices=("longest", "diagonal", "height", "width"),
        help="what --size measures (default longest extent)",
    )
    p.add_argument(
        "--up",
        default="y",
        choices=("y", "z", "-z", "x", "-y"),
        help="with --models: the files' up axis (default y, as ShapeNet / NOCS)",
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--mesh", default="obj", choices=("obj", "ply", "none"), help="mesh format (default obj)"
    )
    p.add_argument(
        "--cloud",
        default="none",
        choices=("npy", "ply", "none"),
        help="canonical point cloud format (default none)",
    )
    p.add_argument("--points", type=int, default=500, help="points per cloud (default 500)")
    p.add_argument("--fps", action="store_true", help="farthest-point sampling for the clouds")
    p.add_argument(
        "--sheet",
        nargs="?",
        const="",
        default=None,
        metavar="PNG",
        help="also save a contact sheet (default <out>/contact_sheet.png)",
    )
    p.add_argument(
        "--sheet-max",
        type=int,
        default=48,
        help="at most this many shapes on the sheet (default 48)",
    )
    p.set_defaults(func=run)
    return p


def _categories(text: str) -> list[str]:
    from cass.categories import NAMES
    from cass.errors import InputError
    from cass.shapes.registry import check_category

    if text.strip().lower() == "all":
        return list(NAMES)
    names = [t for t in (s.strip() for s in text.split(",")) if t]
    if not names:
        raise InputError("--category: expected category names, 'distractor' or 'all'")
    return [check_category(n) for n in names]


def _seeds(text: str) -> list[int]:
    from cass.errors import InputError

    out = []
    for tok in (t.strip() for t in text.split(",")):
        if not tok:
            continue
        try:
            s = int(tok)
        except ValueError:
            raise InputError(f"--seeds: {tok!r} is not an integer; expected e.g. 3,17,42") from None
        if s < 0:
            raise InputError(f"--seeds: seed {s} is negative; expected non-negative integers")
        out.append(s)
    if not out:
        raise InputError("--seeds: expected at least one seed, e.g. 3,17,42")
    return out


def run(args: argparse.Namespace) -> int:
    """Export the requested shapes; returns the exit status."""
    import json
    from pathlib import Path

    from tqdm import tqdm

    from cass.atomic import atomic_write
    from cass.errors import InputError
    from cass.shapes.export import write_cloud, write_mesh
    from cass.shapes.registry import instance_seeds, make_shape
    from cass.shapes.sampling import sample_points

    if args.n <= 0:
        raise InputError(f"--n must be a positive integer, got {args.n}")
    if args.start < 0:
        raise InputError(f"--start must be a non-negative integer, got {args.start}")
    if args.points <= 0:
        raise InputError(f"--points must be a positive integer, got {args.points}")
    if args.sheet_max <= 0:
        raise InputError(f"--sheet-max must be a positive integer, got {args.sheet_max}")
    if args.mesh == "none" and args.cloud == "none" and args.sheet is None:
        raise InputError("nothing to do: --mesh none and --cloud none without --sheet")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {str(out)!r}: exists and is not a folder")
    categories = _categories(args.category)

    tasks = []  # (category, instance id, loader)
    if args.models:
        from cass.shapes.library import ModelDirectory

        if args.seeds:
            raise InputError("--seeds applies to procedural shapes; not with --models")
        size = args.size
        if size is not None and size != "random":
            try:
                size = float(size)
            except ValueError:
                raise InputError(
                    f"--size {size!r}: expected metres (e.g. 0.12) or 'random'"
                ) from None
        lib = ModelDirectory(args.models, size=size, size_mode=args.size_mode, up=args.up)
        for cat in categories:
            split = None if args.split == "all" else args.split
            names = lib.instances(cat, split)[args.start : args.start + args.n]
            tasks += [(cat, name, lambda c=cat, i=name: lib.load(c, i)) for name in names]
        if not tasks:
            raise InputError(
                f"--models {args.models!r}: no {', '.join(categories)} models in split "
                f"{args.split!r} (it has: {', '.join(lib.categories()) or 'none'})"
            )
    else:
        if args.split == "all":
            raise InputError(
                "--split all applies to --models; procedural splits are train/val/test"
            )
        seeds = (
            _seeds(args.seeds)
            if args.seeds
            else [int(s) for s in instance_seeds(args.split, args.n, args.start)]
        )
        for cat in categories:
            tasks += [(cat, s, lambda c=cat, s=s: make_shape(c, s)) for s in seeds]

    index, sheet_shapes = [], []
    for cat, ident, load in tqdm(tasks, desc="shapes", unit="shape", disable=None):
        shape = load()
        entry = {
            "key": shape.key,
            "category": cat,
            "instance": shape.instance,
            "seed": ident if isinstance(ident, int) else None,
            "split": shape.meta.get("split"),
            "size_m": [round(float(x), 6) for x in shape.size],
            "faces": int(len(shape.faces)),
            "files": {},
        }
        folder = out / cat
        if args.mesh != "none":
            path = write_mesh(shape, folder / f"{shape.instance}.{args.mesh}")
            entry["files"]["mesh"] = path.relative_to(out).as_posix()
        if args.cloud != "none":
            seed = ident if isinstance(ident, int) else 0
            pts, cols = sample_points(
                shape, args.points, seed=seed, fps=args.fps, return_colors=True
            )
            path = write_cloud(
                pts,
                folder / f"{shape.instance}_points.{args.cloud}",
                colors=cols if args.cloud == "ply" else None,
            )
            entry["files"]["cloud"] = path.relative_to(out).as_posix()
        if args.sheet is not None and len(sheet_shapes) < args.sheet_max:
            sheet_shapes.append(shape)
        index.append(entry)
    out.mkdir(parents=True, exist_ok=True)
    meta = {
        "source": args.models or "procedural",
        "split": args.split,
        "points": args.points if args.cloud != "none" else None,
        "fps": bool(args.fps),
        "shapes": index,
    }
    atomic_write(out / "index.json", lambda fh: fh.write(json.dumps(meta, indent=1).encode()))
    msg = f"wrote {len(index)} shapes to {out}"
    if args.sheet is not None:
        from cass.shapes.preview import contact_sheet

        sheet = Path(args.sheet) if args.sheet else out / "contact_sheet.png"
        contact_sheet(sheet_shapes, sheet, cols=min(6, len(sheet_shapes)))
        msg += f"; contact sheet {sheet}"
    print(msg)
    return 0

"""``cass show``: write a picture of a frame (colour, depth, masks, NOCS map, 3D boxes)."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser(
        "show", help="picture of dataset frames for a person to check", description=__doc__
    )
    p.add_argument("data", help="dataset root (cass tree or the NOCS data root)")
    p.add_argument(
        "--split",
        default="train",
        help="train|val|test, or camera_train|camera_val|real_train|real_test",
    )
    p.add_argument("--frames", default="0", help="frame indices, e.g. 0,3,7 or 0-4")
    p.add_argument("--out", required=True, help="output folder for the PNGs")
    p.set_defaults(func=run)


def _indices(text: str, n: int) -> list[int]:
    from cass.errors import InputError

    out: list[int] = []
    try:
        for part in text.split(","):
            if "-" in part:
                a, b = (int(v) for v in part.split("-"))
                out += list(range(a, b + 1))
            else:
                out.append(int(part))
    except ValueError:
        raise InputError(f"--frames {text!r}: expected indices like 0,3,7 or 0-4") from None
    bad = [i for i in out if not 0 <= i < n]
    if bad:
        raise InputError(f"--frames {text!r}: index {bad[0]} out of range (the split has {n})")
    return out


def run(args) -> int:
    from pathlib import Path

    from cass.atomic import atomic_write_bytes
    from cass.datasets.encoding import encode_png
    from cass.datasets.reader import NocsDataset
    from cass.viz import frame_panel

    ds = NocsDataset(args.data, args.split)
    for i in _indices(args.frames, len(ds)):
        record = ds[i]
        path = Path(args.out) / f"{record.name.replace('/', '_')}.png"
        atomic_write_bytes(path, encode_png(frame_panel(record)[..., ::-1]))
        print(path)
    return 0

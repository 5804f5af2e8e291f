"""How often ``augment.truncate`` really cuts: the share of drawn cuts that are made.

    python benchmarks/truncation_rate.py DATA_ROOT [--split train] [--samples 400] [--seed 0]

Draws a cut (``truncate_probability`` 1) for ``--samples`` instances chosen at random and
counts, per category, those :func:`cass.datasets.item.truncate_window` makes (a cut is
dropped when the square crop would leave the cached window or hold too few points). At
the default ``truncate_probability`` of 0.5, half the made share of samples is cut.
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

from cass.categories import by_id
from cass.datasets.augment import AugmentConfig
from cass.datasets.instances import InstanceDataset
from cass.datasets.item import truncate_window


def made_and_drawn(ds: InstanceDataset, samples: int, seed: int = 0) -> dict[str, tuple[int, int]]:
    """``{category: (cuts made, cuts drawn)}`` over ``samples`` random instances of ``ds``."""
    aug = AugmentConfig(truncate=True, truncate_probability=1.0)
    made, drawn = Counter(), Counter()
    rng = np.random.default_rng(seed)
    for i in rng.choice(len(ds), min(samples, len(ds)), replace=False):
        name = by_id(int(ds.class_ids[i])).name
        drawn[name] += 1
        made[name] += truncate_window(ds.window(int(i)), ds.spec, aug, rng) is not None
    return {k: (made[k], drawn[k]) for k in sorted(drawn)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", help="dataset root (a cass tree or the NOCS data)")
    ap.add_argument("--split", default="train")
    ap.add_argument("--samples", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.samples < 1:
        raise SystemExit(f"--samples {args.samples}: expected >= 1")
    counts = made_and_drawn(InstanceDataset(args.root, args.split), args.samples, args.seed)
    print("| category | made | drawn |\n|---|---:|---:|")
    for name, (m, d) in counts.items():
        print(f"| {name} | {m} | {d} |")
    m, d = (sum(v) for v in zip(*counts.values(), strict=True))
    print(f"| all | {m} | {d} ({m / d:.0%} made) |")


if __name__ == "__main__":
    main()

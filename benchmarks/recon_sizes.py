"""Size errors of the two reconstructions: from the 3D cloud (VAE) and from RGB-D.

    python benchmarks/recon_sizes.py CHECKPOINT [--data data/cass] [--split val]
        [--instances 400] [--threads 1]

The size the Estimator reports is the box of the reconstruction decoded from the RGB-D
code. This script decodes, for evenly spaced instances of a split (ground-truth crops and
points, no augmentation), both the RGB-D code and the 3D encoder's code of the instance's
ground-truth canonical cloud, and compares each reconstruction's axis-aligned extent with
the cloud's. Per category it prints the median absolute error per axis and of the worst
axis (cm), and the correlation of the predicted with the true extent per axis. The VAE
row bounds what the RGB-D encoder can reach through the shared decoder.
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np
import torch

from cass.categories import by_id
from cass.training.validate import instance_batches, load_model_and_split


def extent(cloud: torch.Tensor) -> torch.Tensor:
    """``(..., M, 3)`` clouds -> ``(..., 3)`` axis-aligned extents ``max - min``."""
    return cloud.amax(dim=-2) - cloud.amin(dim=-2)


def sizes(net, dataset, indices, batch_size: int = 16) -> dict[str, np.ndarray]:
    """Per category, rows of ``[true (3), VAE (3), RGB-D (3)]`` extents in metres."""
    rows = defaultdict(list)
    net.eval()
    with torch.no_grad():
        for _, batch in instance_batches(dataset, indices, batch_size):
            truth = batch["model_points"]
            vae = net.decoder(net.vae(truth).mu)
            rgbd = net.decoder(net.rgbd_encoder(batch["rgb"], batch["choose"], batch["points"]).mu)
            table = torch.cat([extent(truth), extent(vae), extent(rgbd)], dim=1).numpy()
            for cid, row in zip(batch["class_id"].tolist(), table, strict=True):
                rows[by_id(cid).name].append(row)
    return {name: np.array(r) for name, r in sorted(rows.items())}


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a, b)[0, 1]) if len(a) > 2 and a.std() > 0 and b.std() > 0 else np.nan


def fmt(values, digits: int = 1) -> str:
    """``a / b / c`` with ``digits`` decimals."""
    return " / ".join(f"{x:.{digits}f}" for x in values)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--data", default="data/cass")
    ap.add_argument("--split", default="val")
    ap.add_argument("--instances", type=int, default=400)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    net, dataset = load_model_and_split(args.checkpoint, args.data, args.split)
    n = min(args.instances, len(dataset))
    indices = np.linspace(0, len(dataset) - 1, n).round().astype(int)
    print(f"{args.checkpoint}, {args.split}: {n} instances; extents in cm")
    print()
    print(
        "| category | n | true mean x/y/z | VAE median abs error x/y/z | VAE worst axis "
        "| VAE corr x/y/z | RGB-D median abs error x/y/z | RGB-D worst axis | RGB-D corr x/y/z |"
    )
    print("|---|---:|---|---|---:|---|---|---:|---|")
    for name, rows in sizes(net, dataset, indices).items():
        true, vae, rgbd = rows[:, :3] * 100, rows[:, 3:6] * 100, rows[:, 6:] * 100
        cells = [name, str(len(rows)), fmt(true.mean(0))]
        for pred in (vae, rgbd):
            err = np.abs(pred - true)
            corr = [_corr(pred[:, k], true[:, k]) for k in range(3)]
            cells += [fmt(np.median(err, 0)), f"{np.median(err.max(1)):.2f}", fmt(corr, 2)]
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

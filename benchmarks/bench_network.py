"""The network's inference cost (``CassNet.predict``) on the batches the estimator builds,
against the models code of another git revision, timed in one process.

    python benchmarks/bench_network.py [--baseline REV] [--checkpoint MODEL] [--frames 4]
        [--objects 5] [--reps 30] [--threads 1]

Test-split frames are generated with at least ``--objects`` objects; the estimator's
batch of each (ground-truth masks, the first ``--objects`` objects) is captured where it
enters the network (``Estimator.forward_votes``). With ``--baseline`` a second copy of the
network runs the ``src/cass/models/`` files of that revision (each of its modules takes the
baseline's class of the same name: the same weights, the old computation). Every repetition times
each variant once on every frame batch (all objects batched) and on every object alone
(batch 1), alternating which variant goes first, so that a machine whose load changes
slows both alike; medians over the repetitions after one warm-up, and their ratio. The
outputs' largest difference from the baseline's is printed too.
"""

from __future__ import annotations

import argparse
import copy
import importlib.util
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

import torch

from cass.datasets.generate import GenerateConfig, generate
from cass.datasets.reader import NocsDataset
from cass.inference.estimator import Estimator
from cass.inference.pipeline import Pipeline
from cass.inference.segmenters import GtSegmenter

ROOT = Path(__file__).resolve().parents[1]
MODELS = "src/cass/models"


def estimator_batches(est: Estimator, frames: int, objects: int) -> list[dict]:
    """The batches ``est`` gives its network on ``frames`` generated test frames."""
    batches: list[dict] = []
    forward = est.forward_votes

    def capture(batch, votes=None):
        batches.append({k: v.clone() for k, v in batch.items()})
        return forward(batch, votes)

    est.forward_votes = capture
    try:
        with tempfile.TemporaryDirectory() as tmp:
            cfg = GenerateConfig(out=tmp, split="test", frames=4 * frames, seed=7)
            generate(cfg, workers=1, progress=False)
            gt = GtSegmenter()
            for rec in NocsDataset(tmp, "test"):
                if len(batches) == frames:
                    break
                if len(rec.class_ids) >= objects:
                    img = (rec.color, rec.depth, rec.intrinsics.K)
                    est.predict(*img, detections=gt(rec)[:objects], pipeline=Pipeline.network())
    finally:
        est.forward_votes = forward
    if not batches:
        raise SystemExit(f"no generated frame has {objects} objects")
    return batches


def baseline_modules(rev: str) -> dict[str, ModuleType]:
    """The ``cass.models`` modules at git revision ``rev`` that differ from the working
    tree's, loaded under private names: ``{current module name: baseline module}``."""
    names = subprocess.run(
        ["git", "ls-tree", "--name-only", rev, f"{MODELS}/"],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    out = {}
    for path in names:
        if not path.endswith(".py") or path.endswith("__init__.py"):
            continue
        old = subprocess.run(
            ["git", "show", f"{rev}:{path}"], cwd=ROOT, check=True, capture_output=True, text=True
        ).stdout
        if (ROOT / path).exists() and (ROOT / path).read_text() == old:
            continue
        name = "cass.models." + Path(path).stem
        spec = importlib.util.spec_from_loader(f"_baseline_{Path(path).stem}", loader=None)
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        exec(compile(old, f"{rev}:{path}", "exec"), module.__dict__)
        out[name] = module
    return out


def as_baseline(net: torch.nn.Module, modules: dict[str, ModuleType]) -> torch.nn.Module:
    """A copy of ``net`` whose modules of changed files take the baseline's classes."""
    old = copy.deepcopy(net)
    for m in old.modules():
        cls = type(m)
        baseline = modules.get(cls.__module__)
        if baseline is not None and hasattr(baseline, cls.__name__):
            # the baseline's methods first; still an instance of the current class for
            # the unchanged code's isinstance checks
            m.__class__ = type(cls.__name__, (getattr(baseline, cls.__name__), cls), {})
    return old


def _ms(net, batch) -> float:
    t0 = time.perf_counter()
    net.predict(batch)
    return (time.perf_counter() - t0) * 1e3


def _single(batch: dict, j: int) -> dict:
    return {k: v[j : j + 1] for k, v in batch.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--baseline", help="git revision whose src/cass/models to compare with")
    ap.add_argument("--checkpoint", help="model.pt (default: bundled)")
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--objects", type=int, default=5)
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    est = Estimator.from_checkpoint(args.checkpoint, device="cpu", end_network=False)
    batches = estimator_batches(est, args.frames, args.objects)
    nets = {"new": est.net}
    if args.baseline:
        changed = baseline_modules(args.baseline)
        print(f"baseline {args.baseline}: {', '.join(sorted(changed)) or 'no file differs'}")
        nets = {"old": as_baseline(est.net, changed), **nets}
        with torch.no_grad():
            diff = 0.0
            for b in batches:
                old, new = (net.predict(b) for net in nets.values())
                diff = max(diff, *((new[k] - old[k]).abs().max().item() for k in new))
        print(f"largest output difference from the baseline: {diff:.1e}")
    frame = {name: [] for name in nets}
    single = {name: [] for name in nets}
    order = list(nets)
    for rep in range(args.reps + 1):
        for name in order if rep % 2 else order[::-1]:
            net = nets[name]
            f = [_ms(net, b) for b in batches]
            s = [_ms(net, _single(b, j)) for b in batches for j in range(b["rgb"].shape[0])]
            if rep:  # the first is a warm-up
                frame[name].append(statistics.median(f))
                single[name].append(statistics.median(s))
    n = batches[0]["rgb"].shape[0]
    print(
        f"machine: {platform.processor() or platform.machine()}, {args.threads} threads, "
        f"torch {torch.__version__}; {len(batches)} frames of {n} objects, "
        f"{args.reps} interleaved repetitions"
    )
    print(
        "| network (`CassNet.predict`) | "
        + " | ".join(nets)
        + (" | ratio |" if args.baseline else " |")
    )
    print("|---" + "|---:" * (len(nets) + bool(args.baseline)) + "|")
    rows = (
        (f"{n} objects batched, per frame", frame, 1),
        ("per object (batched)", frame, n),
        ("per object (batch 1)", single, 1),
    )
    for label, times, div in rows:
        med = {k: statistics.median(v) / div for k, v in times.items()}
        cells = " | ".join(f"{v:.1f} ms" for v in med.values())
        ratio = f" | {med['old'] / med['new']:.2f}x |" if args.baseline else " |"
        print(f"| {label} | {cells}{ratio}")


if __name__ == "__main__":
    main()

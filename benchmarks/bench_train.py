"""Training step time and samples/s per preset and stage, inference time per object, peak
memory and parameter counts.

    python benchmarks/bench_train.py [--presets tiny,cpu] [--steps 20] [--threads 2]
    python benchmarks/bench_train.py --presets cpu,cpu:pose_head=dense:no_dm=true

A preset may carry model-config overrides after colons, to time variants in one run.

Synthetic batches of the real shapes (``cass.models.batch.example_batch``), so the figures
are the model's cost alone; data loading from the instance cache adds ~4 ms per instance.
Medians over ``--steps`` steps after 3 warm-up steps.
"""

from __future__ import annotations

import argparse
import platform
import resource
import statistics
import time

import torch
import yaml

from cass.models import CassNet, ModelConfig, count_parameters
from cass.models.batch import example_batch

CROPS = {"tiny": 32, "cpu": 96, "paper": 192}


def timed(fn, steps: int, *args) -> float:
    """Median seconds of ``fn(*args)`` over ``steps`` calls after 3 warm-up calls."""
    for _ in range(3):
        fn(*args)
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def train_step(net, batch, stage, opt) -> None:
    opt.zero_grad(set_to_none=True)
    net(batch, stage)["loss"].backward()
    opt.step()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--presets", default="tiny,cpu")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rgbd", type=int, default=4, help="RGB-D instances per batch of 8")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print("| preset | params | stage | step (batch 8) | samples/s |")
    print("|---|---:|---|---:|---:|")
    infer_rows = []
    for spec in args.presets.split(","):
        name, *pairs = spec.split(":")
        bad = [p for p in pairs if "=" not in p]
        if bad:
            ap.error(f"--presets {spec!r}: override {bad[0]!r} is not KEY=VALUE")
        overrides = dict(p.split("=", 1) for p in pairs)
        cfg = ModelConfig.preset(name, **{k: yaml.safe_load(v) for k, v in overrides.items()})
        label = spec.replace(":", " ")
        net = CassNet(cfg)
        params = count_parameters(net)["total"]
        S = CROPS[name]
        batch = example_batch(cfg, batch_size=args.rgbd, n_shapes=8 - args.rgbd, crop_size=S)
        for stage in (1, 2, 3):
            net.set_stage(stage)
            params_stage = [p for p in net.parameters() if p.requires_grad]
            opt = torch.optim.Adam(params_stage, lr=1e-4)
            t = timed(train_step, args.steps, net, batch, stage, opt)
            print(f"| {label} | {params:,} | {stage} | {t * 1000:.0f} ms | {8 / t:.1f} |")
        net.eval()
        one = {
            k: v[:1]
            for k, v in batch.items()
            if torch.is_tensor(v) and k in ("rgb", "choose", "points", "class_id")
        }
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        with torch.no_grad():
            t1 = timed(net.predict, args.steps, one)
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        infer_rows.append((label, t1, peak, before))
    print()
    print("| preset | inference per object (batch 1) | process peak RSS |")
    print("|---|---:|---:|")
    for name, t1, peak, _ in infer_rows:
        print(f"| {name} | {t1 * 1000:.1f} ms | {peak / 1024:.0f} MiB |")
    print(
        f"\nmachine: {platform.machine()}, {args.threads} torch threads, torch {torch.__version__}"
    )


if __name__ == "__main__":
    main()

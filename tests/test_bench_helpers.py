"""The helpers of the timing benchmarks: they must keep up with the code they time."""

import numpy as np
from benchmark_scripts import load_benchmark

from cass.geometry.projection import Intrinsics
from cass.inference.estimator import Estimator
from cass.inference.table import fit_table_plane


def test_bench_network_captures_the_batches_the_estimator_feeds_the_network():
    bench = load_benchmark("bench_network")
    est = Estimator.from_checkpoint(None, device="cpu", end_network=False)
    forward = est.forward_votes
    batches = bench.estimator_batches(est, frames=1, objects=2)
    assert est.forward_votes == forward  # put back
    (batch,) = batches
    assert batch["points"].shape[0] == 2 and batch["class_id"].shape == (2,)
    out = est.net.predict(batch)  # what the benchmark times
    assert out["R"].shape == (2, 3, 3) and out["t"].shape == (2, 3)


def test_bench_table_plane_baseline_is_that_revisions_fit():
    bench = load_benchmark("bench_table_plane")
    old_fit = bench.baseline_fit("HEAD")
    assert old_fit is not fit_table_plane
    intr = Intrinsics(288.75, 288.75, 159.5, 119.5, 320, 240)
    u, v = np.meshgrid(np.arange(320), np.arange(240))
    normal, offset = np.array([0.0, -np.cos(0.8), -np.sin(0.8)]), 0.6
    rays = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones(u.shape)], -1)
    depth = (-offset / (rays @ normal)).astype(np.float32)
    mask = np.zeros(depth.shape, bool)
    mask[100:140, 140:180] = True
    old, new = old_fit(depth, intr.K, [mask]), fit_table_plane(depth, intr.K, [mask])
    assert np.degrees(np.arccos(min(1.0, old.normal @ new.normal))) < 0.05
    assert abs(old.offset - offset) < 1e-3 and abs(new.offset - offset) < 1e-3

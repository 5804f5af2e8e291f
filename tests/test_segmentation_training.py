"""train-segmenter on tiny data: the loss falls, resume is exact, the CLI runs end to end,
the inference file loads (and bad files are refused naming them)."""

import json

import numpy as np
import pytest
import torch
import yaml

from cass.cli import main
from cass.datasets.generate import GenerateConfig, generate
from cass.datasets.reader import NocsDataset
from cass.errors import InputError
from cass.geometry.projection import Intrinsics
from cass.inference.records import Detection
from cass.segmentation import BuiltinSegmenter, evaluate_segmenter
from cass.segmentation.cache import cache_folder, load_cache
from cass.segmentation.category_samples import CategorySamples
from cass.segmentation.config import load_segmenter_config
from cass.segmentation.train import train_segmenter

SMALL = Intrinsics(577.5 / 4, 577.5 / 4, 79.5, 59.5, 160, 120)
TINY = {
    "model": {"widths": [4, 8, 8, 8, 8], "decoder": [8, 8, 8, 8], "head": 8, "out_stride": 4},
    "input": {"width": 160, "height": 120},
    "optim": {"lr": 0.01, "batch_size": 2, "warmup": 1},
    "schedule": {"iterations": 6, "log_every": 2, "checkpoint_every": 3},
    "data": {"eval_split": "val", "val_split": "val"},
    "category": {"enabled": False},  # the category stage has its own tests
    "device": "cpu",
}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("seg_data")
    for split, frames in (("train", 4), ("val", 2)):
        cfg = GenerateConfig(
            out=str(root),
            split=split,
            frames=frames,
            seed=3,
            frames_per_scene=2,
            intrinsics=SMALL,
            noise=False,
        )
        generate(cfg, progress=False)
    return root


@pytest.fixture(scope="module")
def tiny_yaml(tmp_path_factory):
    path = tmp_path_factory.mktemp("seg_cfg") / "tiny.yaml"
    path.write_text(yaml.safe_dump(TINY))
    return path


def tiny(data, tiny_yaml, *overrides):
    torch.set_num_threads(1)
    return load_segmenter_config(tiny_yaml, [f"data.root={data}", *overrides])


def test_cache_is_built_once_and_matches_frames(data, tiny_yaml):
    cfg = tiny(data, tiny_yaml)
    cache = load_cache(data, "train", cfg.input, 4, progress=False)
    assert cache["rgb"].shape == (4, 120, 160, 3) and cache["labels"].shape == (4, 30, 40)
    rec = NocsDataset(data, "train")[1]
    n = len(rec.class_ids)
    np.testing.assert_array_equal(cache["classes"][1, :n], rec.class_ids)
    assert set(np.unique(cache["labels"][1])) <= set(range(n + 1))
    part = cache_folder(data, "train", cfg.input, 4) / "part_00000.npz"
    stamp = part.stat().st_mtime_ns
    load_cache(data, "train", cfg.input, 4, progress=False)
    assert part.stat().st_mtime_ns == stamp  # reused, not rebuilt


def test_tiny_training_lowers_the_loss(data, tiny_yaml, tmp_path):
    cfg = tiny(data, tiny_yaml, "schedule.iterations=40", "schedule.checkpoint_every=100")
    losses = []
    train_segmenter(cfg, tmp_path / "run", progress=False, step_hook=lambda i, v: losses.append(v))
    first = np.mean([v["loss"] for v in losses[:5]])
    last = np.mean([v["loss"] for v in losses[-5:]])
    assert last < 0.7 * first, (first, last)


def test_resume_continues_exactly(data, tiny_yaml, tmp_path):
    cfg = tiny(data, tiny_yaml)
    train_segmenter(cfg, tmp_path / "a", progress=False)

    def stop(done, _):
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_segmenter(cfg, tmp_path / "b", progress=False, step_hook=stop)
    assert not (tmp_path / "b" / "segmenter.pt").exists()
    with pytest.raises(InputError, match="--resume"):
        train_segmenter(cfg, tmp_path / "b", progress=False)
    train_segmenter(cfg, tmp_path / "b", resume=True, progress=False)
    a = torch.load(tmp_path / "a" / "checkpoint.pt", weights_only=False)
    b = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=False)
    assert a["iteration"] == b["iteration"] == 6
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), k
    other = tiny(data, tiny_yaml, "model.head=4")
    with pytest.raises(InputError, match="model settings"):
        train_segmenter(other, tmp_path / "b", resume=True, progress=False)


def test_a_new_category_stage_reuses_the_finished_2d_network(
    data, tiny_yaml, tmp_path, monkeypatch
):
    import cass.segmentation.train as train_module

    cfg = tiny(data, tiny_yaml)
    train_segmenter(cfg, tmp_path / "a", progress=False)
    two_d = torch.load(tmp_path / "a" / "segmenter.pt", weights_only=False)["model"]

    def no_cache(*args, **kwargs):
        raise AssertionError("the finished 2D stage's training cache was loaded")

    def samples(segmenter, root, split, n_points, *args, **kwargs):  # the tiny 2D network
        rng = np.random.default_rng(0)  # finds nothing: detections of random points
        return CategorySamples(
            points=rng.normal(0, 0.05, (8, n_points, 3)).astype(np.float32),
            colors=rng.integers(0, 256, (8, n_points, 3), dtype=np.uint8),
            height=rng.uniform(0.0, 0.2, (8, n_points)).astype(np.float32),
            label=np.arange(8) % 7,
            class_probs=np.full((8, 6), 1 / 6, np.float32),
            peak=np.ones(8, np.float32),
            frame=np.arange(8),
        )

    monkeypatch.setattr(train_module, "load_cache", no_cache)
    monkeypatch.setattr(train_module, "load_category_samples", samples)
    with_category = tiny(
        data,
        tiny_yaml,
        "category.enabled=true",
        "category.iterations=3",
        "category.batch_size=2",
        "category.sample_points=64",
        "category.points=32",
    )
    train_segmenter(with_category, tmp_path / "a", resume=True, progress=False)
    exported = torch.load(tmp_path / "a" / "segmenter.pt", weights_only=False)
    for k, v in two_d.items():
        assert torch.equal(v, exported["model"][k]), k
    assert exported["category"]["net"]["points"] == 32
    seg = BuiltinSegmenter.from_checkpoint(tmp_path / "a" / "segmenter.pt")
    rec = NocsDataset(data, "val")[0]
    dets = seg(rec.color, rec.depth, K=rec.intrinsics.K, score_threshold=0.0)
    assert all(1 <= d.class_id <= 6 for d in dets)


def test_cli_end_to_end_and_inference(data, tiny_yaml, tmp_path):
    out = tmp_path / "cli"
    args = ["train-segmenter", "--config", str(tiny_yaml), "--data", str(data), "--out", str(out)]
    assert main([*args, "--iterations", "4", "--quiet", "--threads", "1"]) == 0
    for name in ("checkpoint.pt", "segmenter.pt", "config.yaml", "scalars.csv", "loss.png"):
        assert (out / name).is_file(), name
    report = json.loads((out / "segmenter_eval.json").read_text())
    assert report["frames"] == 2 and report["split"] == "val" and "AP50" in report["mean"]
    assert "| **mean** |" in (out / "segmenter_eval.md").read_text()
    assert (out / "segmenter.pt").stat().st_size < 200_000
    assert main([*args, "--evaluate-only", "--eval-limit", "1", "--quiet"]) == 0
    assert json.loads((out / "segmenter_eval.json").read_text())["frames"] == 1

    seg = BuiltinSegmenter.from_checkpoint(out / "segmenter.pt", device="cpu")
    assert seg.score_threshold == pytest.approx(0.3)
    rec = NocsDataset(data, "val")[0]
    for rgb, depth in ((rec.color, rec.depth), (rec.color[:100, :150], rec.depth[:100, :150])):
        dets = seg(rgb, depth, score_threshold=0.0)
        assert all(isinstance(d, Detection) for d in dets)
        assert all(d.mask.shape == depth.shape and d.mask.dtype == bool for d in dets)
        assert all(1 <= d.class_id <= 6 and 0.0 <= d.score <= 1.0 for d in dets)
        assert [d.score for d in dets] == sorted((d.score for d in dets), reverse=True)
    with pytest.raises(InputError, match="rgb"):
        seg(rec.color.astype(np.float32), rec.depth)
    with pytest.raises(InputError, match="depth"):
        seg(rec.color, rec.depth[:10])
    also = BuiltinSegmenter.from_checkpoint(out / "checkpoint.pt", score_threshold=0.5)
    assert also.score_threshold == 0.5
    r = evaluate_segmenter(also, data, "val", limit=1)
    assert r["frames"] == 1


def test_from_checkpoint_names_a_bad_file(tmp_path):
    missing = tmp_path / "none.pt"
    with pytest.raises(InputError, match=str(missing)):
        BuiltinSegmenter.from_checkpoint(missing)
    broken = tmp_path / "broken.pt"
    broken.write_bytes(b"not a torch file")
    with pytest.raises(InputError, match=f"{broken}.*not a readable"):
        BuiltinSegmenter.from_checkpoint(broken)
    foreign = tmp_path / "model.pt"
    torch.save({"format": "cass-checkpoint-v1", "model": {}}, foreign)
    with pytest.raises(InputError, match=f"{foreign}.*not a cass segmenter"):
        BuiltinSegmenter.from_checkpoint(foreign)
    with pytest.raises(InputError, match="--resume: no checkpoint"):
        train_segmenter(load_segmenter_config(None, ["data.root=x"]), tmp_path, resume=True)

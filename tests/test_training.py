"""The training loop on the tiny preset: stages, logs, exact resume, errors, DDP with gloo."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from cass.categories import NAMES
from cass.datasets.generate import GenerateConfig, generate
from cass.errors import InputError
from cass.geometry.projection import Intrinsics
from cass.models import ModelConfig
from cass.training import TrainingError, load_config, train
from cass.training.checkpoint import (
    describe_modules,
    init_from_checkpoint,
    load_checkpoint,
    normalized_model_config,
    save_checkpoint,
)
from cass.training.config import DataConfig

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
SMALL = Intrinsics(577.5 / 4, 577.5 / 4, 79.5, 59.5, 160, 120)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("train_data")
    for split, frames in (("train", 6), ("val", 2)):
        generate(
            GenerateConfig(
                out=str(root),
                split=split,
                frames=frames,
                seed=1,
                frames_per_scene=2,
                intrinsics=SMALL,
                noise=False,
            ),
            progress=False,
        )
    return root


def tiny(data, *overrides):
    torch.set_num_threads(1)
    return load_config(CONFIGS / "tiny.yaml", [f"data.root={data}", *overrides])


def state(path):
    return load_checkpoint(path)["model"]


def test_config_presets_and_overrides():
    for name in ("tiny", "cpu", "paper"):
        cfg = load_config(CONFIGS / f"{name}.yaml")
        assert cfg.model_preset == name
        assert all(n > 0 for n in cfg.stage_iterations())
    cfg = load_config(
        CONFIGS / "tiny.yaml",
        ["optim.lr=3e-4", "schedule.stage1=9", "model.latent_dim=48", "data.augment=false"],
    )
    assert (cfg.optim.lr, cfg.schedule.stage1, cfg.model, cfg.data.augment) == (
        3e-4,
        9,
        {"latent_dim": 48},
        False,
    )
    with pytest.raises(InputError, match="unknown key 'optim.lrr'"):
        load_config(None, ["optim.lrr=1"])
    with pytest.raises(InputError, match="expected an integer"):
        load_config(None, ["schedule.stage1=many"])
    with pytest.raises(InputError, match="key=value"):
        load_config(None, ["seed"])


def test_augment_section_picks_the_transforms(data):
    from cass.datasets.augment import AugmentConfig
    from cass.training.distributed import DistInfo
    from cass.training.trainer import build_instances

    assert load_config(CONFIGS / "tiny.yaml").augment == AugmentConfig()
    cfg = tiny(data, "augment.color=false", "augment.mask_pixels=3")
    assert cfg.augment == AugmentConfig(color=False, mask_pixels=3)
    dataset = build_instances(cfg, ModelConfig.tiny().to_dict(), "train", cfg.augment, DistInfo())
    assert dataset.augment == AugmentConfig(color=False, mask_pixels=3)
    # the config round-trips through the dict saved in checkpoints
    from cass.training.config import config_from_dict, config_to_dict

    assert config_from_dict(config_to_dict(cfg)).augment == cfg.augment
    with pytest.raises(InputError, match="unknown key 'augment.colour'"):
        load_config(None, ["augment.colour=false"])
    with pytest.raises(InputError, match=r"augment\.hue=0\.9"):
        load_config(None, ["augment.hue=0.9"])
    with pytest.raises(InputError, match="augment.crop"):
        load_config(None, ["augment.crop=maybe"])


def test_stage_three_fine_tunes_at_a_scaled_learning_rate():
    from cass.training.trainer import _stage_optimizer, build_model

    cfg = load_config(CONFIGS / "tiny.yaml", ["optim.lr=2e-4", "optim.stage3_lr_scale=0.25"])
    net, _ = build_model(cfg)
    lrs = []
    for stage in (1, 2, 3):
        net.set_stage(stage)
        optimizer, _ = _stage_optimizer(net, cfg, stage)
        lrs.append(optimizer.param_groups[0]["lr"])
    assert lrs == pytest.approx([2e-4, 2e-4, 5e-5])


def test_stage_two_may_decay_on_its_own_period():
    from cass.training.trainer import _stage_optimizer, build_model

    overrides = ["optim.lr=1e-3", "optim.decay_every=3", "optim.stage2_decay_every=5"]
    cfg = load_config(CONFIGS / "tiny.yaml", overrides)
    net, _ = build_model(cfg)
    schedules = {}
    for stage in (1, 2, 3):
        net.set_stage(stage)
        optimizer, scheduler = _stage_optimizer(net, cfg, stage)
        lrs = []
        for _ in range(6):
            lrs.append(optimizer.param_groups[0]["lr"])
            optimizer.step()
            scheduler.step()
        schedules[stage] = lrs
    assert schedules[1] == pytest.approx([1e-3] * 3 + [1e-4] * 3)
    assert schedules[2] == pytest.approx([1e-3] * 5 + [1e-4])
    assert schedules[3] == pytest.approx([1e-4] * 3 + [1e-5] * 3)  # stage3_lr_scale 0.1
    with pytest.raises(InputError, match=r"optim\.stage2_decay_every=-1"):
        load_config(CONFIGS / "tiny.yaml", ["optim.stage2_decay_every=-1"])
    with pytest.raises(InputError, match=r"optim\.decay_every=0"):
        load_config(CONFIGS / "tiny.yaml", ["optim.decay_every=0"])


def test_tiny_run_writes_every_artefact(data, tmp_path):
    out = tmp_path / "run"
    result = train(tiny(data), out, progress=False)
    assert result["step"] == 6 + 6 + 4
    for name in (
        "checkpoint.pt",
        "stage1.pt",
        "stage2.pt",
        "stage3.pt",
        "model.pt",
        "config.yaml",
        "scalars.csv",
        "loss_stage1.png",
        "loss_stage3.png",
    ):
        assert (out / name).is_file(), name
    ckpt = load_checkpoint(out / "checkpoint.pt")
    assert ckpt["stage"] == 3 and ckpt["step"] == 16
    assert ckpt["categories"] == ["bottle", "bowl", "camera", "can", "laptop", "mug"]
    assert ckpt["config"]["model_preset"] == "tiny" and ckpt["git_commit"]
    rows = (out / "scalars.csv").read_text().splitlines()
    names = {r.split(",")[3] for r in rows[1:]}
    assert {"loss", "lr", "sec_per_it"} <= names


def test_killed_and_resumed_run_ends_with_identical_weights(data, tmp_path):
    straight = tmp_path / "straight"
    train(tiny(data), straight, progress=False)

    def kill_at_step_8(step):
        if step == 8:  # mid stage 2; the last checkpoint is at stage 2 iteration 0 or 3
            raise KeyboardInterrupt

    broken = tmp_path / "broken"
    with pytest.raises(KeyboardInterrupt):
        train(tiny(data), broken, progress=False, step_hook=kill_at_step_8)
    assert load_checkpoint(broken / "checkpoint.pt")["step"] < 8
    train(tiny(data), broken, resume=True, progress=False)
    a, b = state(straight / "model.pt"), state(broken / "model.pt")
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)


def test_resume_refuses_another_config_and_a_used_folder(data, tmp_path):
    out = tmp_path / "run"
    train(tiny(data, "schedule.stage2=0", "schedule.stage3=0"), out, progress=False)
    with pytest.raises(InputError, match="already holds a run"):
        train(tiny(data), out, progress=False)
    with pytest.raises(InputError, match="another model config.*latent_dim"):
        train(tiny(data, "model.latent_dim=40"), out, resume=True, progress=False)
    with pytest.raises(InputError, match="no checkpoint"):
        train(tiny(data), tmp_path / "empty", resume=True, progress=False)


def test_stored_model_configs_gain_new_keys_and_name_the_file_on_unknown_ones():
    old = ModelConfig.tiny().to_dict()
    del old["geo_pool"]  # a checkpoint older than the key
    assert normalized_model_config(old, "old.pt")["geo_pool"] == "mean"
    with pytest.raises(InputError, match=r"checkpoint new\.pt: unknown model config key 'x'"):
        normalized_model_config({**old, "x": 1}, "new.pt")


def test_describe_modules_names_few_and_counts_many():
    head = ["pose_head.rotation.6.weight", "pose_head.rotation.6.bias"]
    assert describe_modules(head) == "pose_head.rotation.6"
    geo = [f"geo_encoder.mlp.{i}.{p}" for i in range(5) for p in ("weight", "bias")]
    assert describe_modules(geo + head) == "geo_encoder (10 tensors), pose_head (2 tensors)"


def test_init_skip_leaves_the_named_modules_at_their_initialisation(tmp_path):
    from cass.models import CassNet

    torch.manual_seed(0)
    cats = list(NAMES)
    trained = CassNet(ModelConfig.tiny())
    with torch.no_grad():
        for p in trained.parameters():
            p.add_(1.0)
    path = tmp_path / "trained.pt"
    save_checkpoint(path, {"model": trained.state_dict(), "categories": cats})
    fresh = CassNet(ModelConfig.tiny())
    before = {k: v.clone() for k, v in fresh.state_dict().items()}
    warm = init_from_checkpoint(fresh, path, cats, skip=["pose_head", "vae.encoder"])
    after, theirs = fresh.state_dict(), trained.state_dict()
    skipped = [k for k in after if k.startswith(("pose_head.", "vae.encoder."))]
    assert skipped and sorted(skipped) == warm["skipped"]
    for k, v in after.items():
        torch.testing.assert_close(v, before[k] if k in skipped else theirs[k], msg=k)
    with pytest.raises(InputError, match=r"--init-skip 'pose'.*pose_head"):
        init_from_checkpoint(fresh, path, cats, skip=["pose"])


def _save_with_config(path, net) -> None:
    """A checkpoint of ``net`` as ``--init`` reads it: weights, categories, model config."""
    ckpt = {"model": net.state_dict(), "categories": list(NAMES), "model_config": net.cfg.to_dict()}
    save_checkpoint(path, ckpt)


@pytest.mark.parametrize(
    ("before", "after"),
    [
        ({}, {"dense_pixels": True}),
        ({"dense_pixels": True}, {"dense_pixels": True, "border_inputs": True}),
        ({}, {"dense_pixels": True, "border_inputs": True}),  # both at once, in their order
    ],
    ids=["pixels", "border_after_pixels", "pixels_and_border"],
)
def test_init_widens_a_head_given_new_inputs_without_changing_its_output(tmp_path, before, after):
    from cass.models import CassNet, example_batch

    torch.manual_seed(0)
    old = CassNet(ModelConfig.tiny(pose_head="dense", **before))
    path = tmp_path / "geometry_votes.pt"
    _save_with_config(path, old)
    new = CassNet(ModelConfig.tiny(pose_head="dense", **after))
    warm = init_from_checkpoint(new, path, list(NAMES))
    firsts = [f"pose_head.{b}.0.weight" for b in ("confidence", "rotation", "translation")]
    assert sorted(warm["widened"]) == firsts and warm["skipped"] == []
    width = old.state_dict()[firsts[0]].shape[1]
    for k in firsts:  # the old columns first, the new (pixel) ones at zero
        torch.testing.assert_close(new.state_dict()[k][:, :width], old.state_dict()[k])
        assert not new.state_dict()[k][:, width:].any() and new.state_dict()[k].shape[1] > width
    b = example_batch(old.cfg, 3, 0, 32, seed=1)
    old.eval(), new.eval()
    before, after = old.predict(b), new.predict(b)
    for key in ("R", "t", "confidence", "size"):
        torch.testing.assert_close(after[key], before[key], msg=key)


def test_init_widens_the_rgbd_latent_heads_for_mean_plus_max_without_changing_the_code(tmp_path):
    from cass.models import CassNet, example_batch

    torch.manual_seed(0)
    old = CassNet(ModelConfig.tiny())
    path = tmp_path / "mean_pooled.pt"
    _save_with_config(path, old)
    new = CassNet(ModelConfig.tiny(rgbd_pool="mean+max"))
    warm = init_from_checkpoint(new, path, list(NAMES))
    assert sorted(warm["widened"]) == [
        "rgbd_encoder.head.logvar.weight",
        "rgbd_encoder.head.mu.weight",
    ]
    b = example_batch(old.cfg, 3, 0, 32, seed=1)
    old.eval(), new.eval()
    before, after = old.predict(b), new.predict(b)
    for key in ("code", "recon", "R", "t", "size"):
        torch.testing.assert_close(after[key], before[key], msg=key)


@pytest.mark.parametrize(
    ("before", "after", "layers"),
    [
        # the max-trained columns would receive the mean, which goes first
        ({"pool": "max"}, {"pool": "max", "rgbd_pool": "mean+max"}, ["rgbd_encoder.head."]),
        # F_vf is inserted before F_pho and F_geo, so the old columns would shift
        ({"no_cass": True}, {}, ["pose_head.rotation.0.", "pose_head.translation.0."]),
        # the pixel columns would land on F_geo's new max half
        (
            {"pose_head": "dense", "dense_pixels": True},
            {"pose_head": "dense", "dense_pixels": True, "geo_pool": "mean+max"},
            ["pose_head.confidence.0.", "pose_head.rotation.0."],
        ),
        # pixel features go before the border ones, so the border columns would shift
        (
            {"pose_head": "dense", "border_inputs": True},
            {"pose_head": "dense", "border_inputs": True, "dense_pixels": True},
            ["pose_head.confidence.0.", "pose_head.translation.0."],
        ),
        # border inputs added, but the pixel features they follow changed width
        (
            {"pose_head": "dense", "dense_pixels": True, "pose_pho_channels": 8},
            {
                "pose_head": "dense",
                "dense_pixels": True,
                "pose_pho_channels": 16,
                "border_inputs": True,
            },
            ["pose_head.confidence.0.", "pose_head.rotation.0."],
        ),
    ],
    ids=[
        "max_to_mean+max",
        "no_cass_to_full",
        "pixels_then_geo_mean+max",
        "border_then_pixels",
        "border_with_wider_pixels",
    ],
)
def test_init_restarts_layers_whose_new_inputs_are_not_appended(tmp_path, before, after, layers):
    from cass.models import CassNet

    old = CassNet(ModelConfig.tiny(**before))
    path = tmp_path / "other_inputs.pt"
    _save_with_config(path, old)
    warm = init_from_checkpoint(CassNet(ModelConfig.tiny(**after)), path, list(NAMES))
    assert warm["widened"] == []
    for prefix in layers:
        assert any(k.startswith(prefix) for k in warm["skipped"]), prefix


def test_init_starts_a_later_stage_from_another_runs_weights(data, tmp_path):
    first = tmp_path / "stage1_only"
    train(tiny(data, "schedule.stage2=0", "schedule.stage3=0"), first, progress=False)
    s1 = state(first / "stage1.pt")
    # the pose stage alone, with another rotation output: stage 1's tensors come over, the
    # pose head's last rotation layer (4 -> 6 numbers per class) keeps its initialisation
    out = tmp_path / "pose"
    cfg = tiny(data, "schedule.stage1=0", "schedule.stage3=0", "model.rotation=6d")
    result = train(cfg, out, progress=False, init=first / "stage1.pt")
    assert result["step"] == 6  # stage 2 only
    after = load_checkpoint(out / "model.pt")
    assert after["init"] == str(first / "stage1.pt")
    frozen = [k for k in s1 if k.startswith(("vae.", "decoder.", "rgbd_encoder."))]
    assert frozen
    for k in frozen:  # stage 1's modules were loaded and stay frozen in stage 2
        torch.testing.assert_close(after["model"][k], s1[k], rtol=0, atol=0, msg=k)
    last = max(
        (k for k in after["model"] if k.startswith("pose_head.rotation.")),
        key=lambda k: int(k.split(".")[2]),
    )
    assert after["model"][last].shape[0] == 6 * 6  # 6 classes, 6 numbers each
    with pytest.raises(InputError, match="--init starts a new run"):
        train(cfg, out, resume=True, progress=False, init=first / "stage1.pt")
    with pytest.raises(InputError, match="--init-skip .* give --init too"):
        train(cfg, tmp_path / "z", progress=False, init_skip=["pose_head"])
    with pytest.raises(InputError, match="categories"):
        train(tiny(data, "data.categories=mug"), tmp_path / "x", init=first / "stage1.pt")
    with pytest.raises(InputError, match="not found"):
        train(cfg, tmp_path / "y", progress=False, init=tmp_path / "missing.pt")


def test_nan_loss_stops_and_keeps_the_last_good_checkpoint(data, tmp_path, monkeypatch):
    from cass.models import CassNet

    forward = CassNet.forward
    calls = {"n": 0}

    def poisoned(self, batch, stage):
        calls["n"] += 1
        out = forward(self, batch, stage)
        if calls["n"] == 5:
            out["loss"] = out["loss"] * float("nan")
        return out

    monkeypatch.setattr(CassNet, "forward", poisoned)
    out = tmp_path / "run"
    with pytest.raises(TrainingError, match=r"non-finite loss at stage 1, iteration 4"):
        train(tiny(data), out, progress=False)
    good = load_checkpoint(out / "checkpoint.pt")
    assert good["step"] == 3
    assert all(torch.isfinite(v).all() for v in good["model"].values() if v.is_floating_point())


def test_bad_data_directory(tmp_path):
    (tmp_path / "nothing").mkdir()
    with pytest.raises(InputError):
        train(tiny(tmp_path / "nothing"), tmp_path / "run", progress=False)


def test_cli_train_end_to_end(data, tmp_path, capsys):
    from cass.cli import main

    code = main(
        [
            "train",
            "--config",
            str(CONFIGS / "tiny.yaml"),
            "--data",
            str(data),
            "--out",
            str(tmp_path / "run"),
            "--quiet",
            "--set",
            "schedule.stage3=2",
            "--set",
            "schedule.val_every=6",
        ]
    )
    assert code == 0
    assert "14 iterations" in capsys.readouterr().out
    rows = (tmp_path / "run" / "scalars.csv").read_text()
    assert "val/IoU25" in rows and "val/CD" in rows and "val/rot_deg/all" in rows
    assert (
        main(["train", "--data", str(data), "--out", str(tmp_path / "r2"), "--set", "optim.nope=1"])
        == 2
    )


def test_ddp_two_cpu_processes_stay_in_sync(data, tmp_path):
    """torchrun with the gloo backend: two ranks train and end with identical weights."""
    out = tmp_path / "ddp"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc_per_node",
        "2",
        "--master_port",
        "29517",
        "-m",
        "cass",  # python -m cass, as the docs launch it
        "train",
        "--config",
        str(CONFIGS / "tiny.yaml"),
        "--data",
        str(data),
        "--out",
        str(out),
        "--quiet",
        "--no-val",
        "--set",
        "device=cpu",
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [r.split(",") for r in (out / "scalars.csv").read_text().splitlines()[1:]]
    spreads = [float(r[4]) for r in rows if r[3] == "dist/param_spread"]
    assert len(spreads) == 3 and max(spreads) == 0.0


def test_trained_model_scored_on_a_split_with_ground_truth_masks(data, tmp_path):
    from cass.cli import main
    from cass.training.validate import evaluate_checkpoint

    out = tmp_path / "run"
    train(tiny(data), out, progress=False)
    report = evaluate_checkpoint(out / "model.pt", data, "val", tmp_path / "eval", device="cpu")
    assert report.frames == 2
    assert (tmp_path / "eval" / "report.md").is_file()
    assert report.reconstruction_table()["mean"]["pairs"] > 0
    # the written result pickles are what `cass evaluate` scores, with the same numbers
    assert (
        main(
            [
                "evaluate",
                str(tmp_path / "eval" / "results"),
                "--quiet",
                "--json",
                str(tmp_path / "m.json"),
            ]
        )
        == 0
    )
    import json

    again = json.loads((tmp_path / "m.json").read_text())["metrics"]["mean"]
    assert again == report.metrics["mean"]


def test_exported_weights_hold_what_inference_needs_and_load(data, tmp_path):
    from cass.inference.estimator import Estimator
    from cass.training.export import export_weights

    out = tmp_path / "run"
    train(tiny(data, "schedule.stage3=0"), out, progress=False)
    dst = tmp_path / "weights.pt"
    export_weights(out / "stage2.pt", dst)
    small = load_checkpoint(dst)
    assert {"optimizer", "rng", "loader", "scheduler"}.isdisjoint(small)
    assert small["stage"] == 2 and small["source"]["file"] == "stage2.pt"
    for k, v in state(out / "stage2.pt").items():
        torch.testing.assert_close(small["model"][k], v, rtol=0, atol=0)
    assert Estimator.from_checkpoint(dst, device="cpu").categories == small["categories"]
    with pytest.raises(InputError, match="not found"):
        export_weights(tmp_path / "missing.pt", tmp_path / "x.pt")


def test_lying_repeat_draws_lying_instances_more_often(data, tmp_path):
    from cass.datasets.instances import InstanceDataset
    from cass.training.distributed import DistInfo
    from cass.training.trainer import oversample

    ds = InstanceDataset(data, "train", crop_size=32, n_points=64, n_model_points=64)
    cats = list(NAMES)
    lying = ds.tilts() > 45
    assert 0 < lying.sum() < len(ds)
    assert oversample(ds, 1, "", cats, DistInfo()) is ds
    view = oversample(ds, 3, "", cats, DistInfo())
    assert len(view) == len(ds) + 2 * lying.sum()
    assert (np.bincount(view.source, minlength=len(ds)) == np.where(lying, 3, 1)).all()
    for bad in ("0", "-1", "2.5", "true"):  # refused when the config is read
        with pytest.raises(InputError, match="data.lying_repeat"):
            tiny(data, f"data.lying_repeat={bad}")
    for bad in (0, 2.5, True):  # and when it is built in code
        with pytest.raises(InputError, match=r"data.lying_repeat=.*expected an integer >= 1"):
            DataConfig(lying_repeat=bad)
    out = tmp_path / "run"
    train(tiny(data, "data.lying_repeat=3", "schedule.stage3=0"), out, progress=False)
    assert load_checkpoint(out / "checkpoint.pt")["loader"]["n_instances"] == len(view)


def test_category_repeat_draws_chosen_categories_more_often(data, tmp_path):
    from cass.categories import by_name
    from cass.datasets.instances import InstanceDataset
    from cass.training.config import parse_category_repeat
    from cass.training.distributed import DistInfo
    from cass.training.trainer import oversample

    ds = InstanceDataset(data, "train", crop_size=32, n_points=64, n_model_points=64)
    cats = list(NAMES)
    camera, mug = by_name("camera").id, by_name("mug").id
    assert parse_category_repeat("camera:2, MUG:3", cats) == {camera: 2, mug: 3}
    assert oversample(ds, 1, "camera:1", cats, DistInfo()) is ds
    lying = ds.tilts() > 45
    view = oversample(ds, 2, "camera:2,mug:3", cats, DistInfo())
    # a naive count per item: 2 if lying, times its category's count
    expected = [
        (2 if lying[i] else 1) * {camera: 2, mug: 3}.get(int(c), 1)
        for i, c in enumerate(ds.class_ids)
    ]
    assert (np.bincount(view.source, minlength=len(ds)) == np.array(expected)).all()
    assert bool(np.isin(ds.class_ids, [camera, mug]).any())  # the check is not idle
    for bad, match in (
        ("camera", "category:count"),
        ("camera:0", "category:count"),
        ("camera:x", "category:count"),
        ("cup:2", "unknown category 'cup'"),
        ("bowl:2", "not among data.categories"),
    ):
        with pytest.raises(InputError, match=match):
            oversample(ds, 1, bad, [c for c in cats if c != "bowl"], DistInfo())
    # a bad spec is refused with the config, before any data is read
    with pytest.raises(InputError, match="data.category_repeat"):
        load_config(CONFIGS / "tiny.yaml", ["data.category_repeat=cup:2"])


def test_paper_preset_is_the_papers_recipe_and_serves_the_pose_stages_8_views():
    from cass.training import build_model
    from cass.training.distributed import DistInfo
    from cass.training.loaders import StageLoaders

    cfg = load_config(CONFIGS / "paper.yaml")
    assert cfg.optim.lr == 1e-4 and cfg.optim.stage3_lr_scale == 1.0
    assert cfg.data.mixing == "random" and cfg.data.pose_batch == 8 and not cfg.data.resize
    _, mcfg = build_model(cfg)
    assert mcfg["kl_weight"] == 1.0 and mcfg["rot_weight"] == 0.0 and not mcfg["pho_project"]
    loaders = StageLoaders(cfg, mcfg, instances=None, info=DistInfo())
    assert loaders.plan(1) == ("mixed", 4, 4, "random")
    assert loaders.plan(2) == ("pose2", 8, 0, "fixed")  # no shapes loaded to be ignored
    assert loaders.plan(3) == ("pose3", 8, 4, "fixed")
    cpu = load_config(CONFIGS / "cpu_dense.yaml")  # the presets before it keep one loader
    _, cpu_model = build_model(cpu)
    plans = {StageLoaders(cpu, cpu_model, None, DistInfo()).plan(s)[0] for s in (1, 2, 3)}
    assert plans == {"mixed"}
    with pytest.raises(InputError, match="pose_batch"):
        load_config(CONFIGS / "tiny.yaml", ["data.mixing=random"])


def test_pose_stage_batches_hold_pose_batch_views_and_a_paper_style_run_resumes(data, tmp_path):
    from cass.training.loaders import StageLoaders

    overrides = ["data.mixing=random", "data.pose_batch=3"]
    seen = {}
    real_for_stage = StageLoaders.for_stage

    def spy(self, stage):
        loader = real_for_stage(self, stage)
        if stage not in seen:
            b = next(iter([loader.items[k] for k in loader.batch_keys(0)]), None)
            seen[stage] = (loader.sampler.rgbd_per_batch, loader.sampler.shapes_per_batch, b)
        return loader

    StageLoaders.for_stage = spy
    try:
        straight = tmp_path / "straight"
        train(tiny(data, *overrides), straight, progress=False)
    finally:
        StageLoaders.for_stage = real_for_stage
    assert seen[2][:2] == (3, 0) and seen[3][:2] == (3, 2)  # tiny: batch 4, 2 views

    def kill(step):
        if step == 9:
            raise KeyboardInterrupt

    broken = tmp_path / "broken"
    with pytest.raises(KeyboardInterrupt):
        train(tiny(data, *overrides), broken, progress=False, step_hook=kill)
    train(tiny(data, *overrides), broken, resume=True, progress=False)
    a, b = state(straight / "model.pt"), state(broken / "model.pt")
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)


def test_nocs_baseline_trains_and_is_scored_by_the_estimator_and_the_evaluator(data, tmp_path):
    import json

    from cass.cli import main
    from cass.training.validate import evaluate_checkpoint

    out = tmp_path / "nocs"
    result = train(tiny(data, "model.method=nocs"), out, progress=False)
    assert result["step"] == 16 and "nocs" in result["last"]
    ckpt = load_checkpoint(out / "model.pt")
    assert ckpt["model_config"]["method"] == "nocs"
    report = evaluate_checkpoint(out / "model.pt", data, "val", tmp_path / "eval", device="cpu")
    assert report.frames == 2
    pytest.importorskip("onnxruntime")
    from cass.inference.estimator import Estimator

    with pytest.raises(InputError, match="torch backend"):
        Estimator.from_checkpoint(out / "model.pt", device="cpu", backend="onnx")
    paper = ["--refine", "none", "--shape", "network", "--score", "detection"]
    paper += ["--table", "none", "--box", "recon"]
    for name, steps in (("default", []), ("paper", paper)):
        args = ["infer", str(data), "--split", "val", "--checkpoint", str(out / "model.pt")]
        args += ["--segmenter", "gt", "--out", str(tmp_path / name), "--overlays", "0"]
        assert main([*args, *steps, "--device", "cpu"]) == 0, name
        assert (
            main(
                [
                    "evaluate",
                    str(tmp_path / name / "results"),
                    "--quiet",
                    "--json",
                    str(tmp_path / f"{name}.json"),
                ]
            )
            == 0
        )
        metrics = json.loads((tmp_path / f"{name}.json").read_text())["metrics"]
        assert "mean" in metrics

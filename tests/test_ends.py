"""The end network: its input, shapes and gradients, learning, training runs and loading."""

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from cass.cli import main
from cass.datasets.generate import GenerateConfig, generate
from cass.ends import END_CATEGORIES, LOOK_ALIKE, EndClassifier, EndNet, EndNetConfig, end_input
from cass.ends.samples import EndSamples, load_end_samples
from cass.ends.train import EndBatches, EndsConfig, load_ends_config, score_ends, train_ends
from cass.errors import InputError
from cass.geometry.projection import Intrinsics
from cass.geometry.rotations import axis_angle_to_matrix, random_rotations
from cass.training.checkpoint import load_checkpoint, save_checkpoint

SMALL = Intrinsics(577.5 / 4, 577.5 / 4, 79.5, 59.5, 160, 120)
TINY = ["width=8", "points=32", "sample_points=64", "batch_size=8", "workers=1", "device=cpu"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("ends_data")
    for split, frames, seed in (("train", 3, 1), ("val", 2, 2)):
        cfg = GenerateConfig(
            out=str(root),
            split=split,
            frames=frames,
            seed=seed,
            intrinsics=SMALL,
            categories="bottle,can,mug",
        )
        generate(cfg, progress=False)
    return root


def test_end_input_is_the_points_in_the_estimates_box_frame():
    rng = np.random.default_rng(0)
    R, t, size = (
        random_rotations(1, rng)[0],
        np.array([0.1, -0.2, 0.9]),
        np.array([0.03, 0.04, 0.12]),
    )
    local = rng.uniform(-0.5, 0.5, (20, 3)) * size
    colors = rng.integers(0, 256, (20, 3)).astype(np.uint8)
    x = end_input(local @ R.T + t, colors, R, t, size)
    assert x.shape == (20, 6) and x.dtype == np.float32
    np.testing.assert_allclose(x[:, :3], local / 0.13, atol=1e-6)  # |size| = 0.13
    np.testing.assert_allclose(x[:, 3:], colors / 255.0 - 0.5, atol=1e-6)
    # the look-alike estimate sees the same points with y and z negated
    turned = end_input(local @ R.T + t, colors, R @ LOOK_ALIKE, t, size)
    np.testing.assert_allclose(turned[:, :3], x[:, :3] * [1, -1, -1], atol=1e-6)
    with pytest.raises(InputError, match="no extent"):
        end_input(local, colors, R, t, np.zeros(3))


def test_the_look_alike_is_the_estimators_half_turn_about_the_table_up_to_a_turn_about_y():
    """For a bottle or can lying on the table (y in the plane) the estimator turns it about
    the table normal; the end network was asked about R @ LOOK_ALIKE. The two differ by a
    turn about the object's own y axis, which such objects are symmetric about."""
    rng = np.random.default_rng(1)
    for R in random_rotations(5, rng):
        normal = R[:, 0] * np.cos(0.3) + R[:, 2] * np.sin(0.3)  # across y: the object lies
        about_normal = axis_angle_to_matrix(normal * np.pi) @ R
        between = (R @ LOOK_ALIKE).T @ about_normal
        np.testing.assert_allclose(between @ [0, 1, 0], [0, 1, 0], atol=1e-9)


def test_end_net_shapes_and_gradients_reach_every_parameter():
    net = EndNet(EndNetConfig(width=16, points=32))
    x = torch.randn(4, 32, 6)
    category = torch.tensor([0, 1, 2, 0])
    logits = net(x, category)
    assert logits.shape == (4,)
    logits.sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in net.parameters())
    # each category has its own output: changing one category's head moves only its logits
    with torch.no_grad():
        before = net.eval()(x, category)
        net.head[-1].bias[1] += 1.0
        after = net(x, category)
    np.testing.assert_allclose((after - before).numpy(), [0, 1, 0, 0], atol=1e-6)


def _cones(n: int, seed: int) -> EndSamples:
    """Synthetic bottles: points on a cone narrowing to +y, red above the middle and blue
    below, standing in random poses (the end is plain to see, so it can be learned)."""
    rng = np.random.default_rng(seed)
    P = 64
    y = rng.uniform(-0.5, 0.5, (n, P))
    theta = rng.uniform(0, 2 * np.pi, (n, P))
    radius = 0.3 * (0.6 - y)
    local = np.stack([radius * np.cos(theta), y, radius * np.sin(theta)], -1) * 0.1
    colors = np.where((y > 0)[..., None], [200, 30, 30], [30, 30, 200]).astype(np.uint8)
    R = random_rotations(n, rng)
    t = rng.uniform(-0.2, 0.2, (n, 3)) + [0, 0, 1]
    points = np.einsum("nij,npj->npi", R, local) + t[:, None]
    return EndSamples(
        points=points.astype(np.float32),
        colors=colors,
        R=R,
        t=t,
        size=np.tile([0.036, 0.1, 0.036], (n, 1)),
        category=np.zeros(n, np.int64),
        lying=rng.random(n) < 0.5,
    )


def test_a_short_run_learns_which_end_is_which():
    torch.manual_seed(0)
    cfg = EndsConfig(width=16, points=32, sample_points=64, batch_size=32, lr=3e-3)
    batches = EndBatches(_cones(64, 0), cfg)
    net = EndNet(cfg.net)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    losses = []
    for _ in range(120):
        x, category, turned = next(batches)
        loss = torch.nn.functional.binary_cross_entropy_with_logits(net(x, category), turned)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert np.mean(losses[-20:]) < 0.5 * np.mean(losses[:20])
    scores = score_ends(EndClassifier(net), _cones(40, 1), cfg)  # unseen cones
    assert scores["all"] > 0.9 and scores["bottle/all"] == scores["all"]
    assert set(scores) == {"bottle/all", "bottle/lying", "all", "lying"}


def test_config_values_are_checked_and_overridable(tmp_path):
    cfg = load_ends_config(None, ["lr=3e-4", "iterations=10", "device=cpu"])
    assert cfg.lr == 3e-4 and cfg.iterations == 10 and cfg.width == EndsConfig().width
    with pytest.raises(InputError, match="unknown key 'lr_max'"):
        load_ends_config(None, ["lr_max=1"])
    with pytest.raises(InputError, match="expected key=value"):
        load_ends_config(None, ["lr"])
    with pytest.raises(InputError, match="points=600 > sample_points=512"):
        load_ends_config(None, ["points=600"])
    for bad in ("iterations=0", "checkpoint_every=0", "lying_weight=0", "color_jitter=1"):
        with pytest.raises(InputError, match=f"override '{bad}': ends config {bad}"):
            load_ends_config(None, [bad])
    with pytest.raises(InputError, match="override 'lr=fast': config lr='fast'"):
        load_ends_config(None, ["lr=fast"])
    assert load_ends_config(Path(__file__).parents[1] / "configs" / "ends.yaml") == EndsConfig()
    preset = tmp_path / "ends.yaml"
    preset.write_text("width: 16\nwhat: 1\n")
    with pytest.raises(InputError, match=f"{preset}: unknown key 'what'"):
        load_ends_config(preset)


def test_samples_are_each_instances_depth_points_in_its_true_pose(data, monkeypatch):
    samples = load_end_samples(data, "train", n_points=64)
    assert (data / "cache" / "ends" / "train_64.npz").is_file()
    assert len(samples) > 0 and samples.points.shape == (len(samples), 64, 3)
    assert set(samples.category.tolist()) <= {0, 1, 2}
    for i in range(len(samples)):
        local = (samples.points[i] - samples.t[i]) @ samples.R[i]
        # the observed surface lies in the instance's box (a mask edge may leak a little)
        inside = np.all(np.abs(local) <= samples.size[i] / 2 + 0.01, axis=1)
        assert inside.mean() > 0.9
    cache = data / "cache" / "ends" / "train_64.npz"

    def key() -> str:
        with np.load(cache) as stored:
            return str(stored["key"])

    written = key()
    with monkeypatch.context() as m:  # a second load reads the cache, not the frames
        m.setattr("cass.ends.samples.collect_end_samples", None)
        again = load_end_samples(data, "train", n_points=64)
    np.testing.assert_array_equal(again.points, samples.points)
    # a colour image rewritten (the index's fingerprint sees only masks, depth and meta)
    colour = next((data / "train").glob("*/*_color.png"))
    stat = colour.stat()
    os.utime(colour, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    load_end_samples(data, "train", n_points=64)
    assert key() != written
    with pytest.raises(InputError, match="split 'test'"):
        load_end_samples(data, "test", n_points=64)


def test_a_killed_and_resumed_run_ends_with_the_same_weights(data, tmp_path):
    cfg = load_ends_config(None, [*TINY, "iterations=6", "checkpoint_every=3", "log_every=2"])
    whole = train_ends(cfg, data, tmp_path / "whole", progress=False)
    assert whole["iterations"] == 6 and np.isfinite(whole["loss"])
    # a run stopped after its checkpoint at iteration 3, then resumed to 6
    part = load_ends_config(None, [*TINY, "iterations=3", "checkpoint_every=3", "log_every=2"])
    train_ends(part, data, tmp_path / "cut", progress=False)
    assert load_checkpoint(tmp_path / "cut" / "checkpoint.pt")["iteration"] == 3
    resumed = train_ends(cfg, data, tmp_path / "cut", resume=True, progress=False)
    assert resumed["iterations"] == 6
    a = load_checkpoint(tmp_path / "whole" / "ends.pt")["model"]
    b = load_checkpoint(tmp_path / "cut" / "ends.pt")["model"]
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)
    for name in ("config.yaml", "scalars.csv", "loss.png", "ends_eval.json"):
        assert (tmp_path / "whole" / name).is_file()
    scores = json.loads((tmp_path / "whole" / "ends_eval.json").read_text())
    assert scores == whole["scores"] and all(0 <= v <= 1 for v in scores.values())


def test_runs_refuse_a_used_folder_a_missing_checkpoint_and_another_network(data, tmp_path):
    cfg = load_ends_config(None, [*TINY, "iterations=2"])
    train_ends(cfg, data, tmp_path / "run", progress=False)
    with pytest.raises(InputError, match="already holds a run"):
        train_ends(cfg, data, tmp_path / "run", progress=False)
    with pytest.raises(InputError, match="no checkpoint"):
        train_ends(cfg, data, tmp_path / "empty", resume=True, progress=False)
    wider = load_ends_config(None, [*TINY, "iterations=4", "width=16"])
    with pytest.raises(InputError, match=r"made with width=8 \(now 16\)"):
        train_ends(wider, data, tmp_path / "run", resume=True, progress=False)
    reseeded = load_ends_config(None, [*TINY, "iterations=4", "seed=1"])
    with pytest.raises(InputError, match=r"made with seed=0 \(now 1\)"):
        train_ends(reseeded, data, tmp_path / "run", resume=True, progress=False)
    longer = load_ends_config(None, [*TINY, "iterations=4", "log_every=1"])
    assert (
        train_ends(longer, data, tmp_path / "run", resume=True, progress=False)["iterations"] == 4
    )


def test_several_roots_train_on_the_union_and_a_resume_needs_the_same_data(data, tmp_path):
    other = tmp_path / "other"
    for split, seed in (("train", 5), ("val", 6)):
        cfg = GenerateConfig(
            out=str(other),
            split=split,
            frames=2,
            seed=seed,
            intrinsics=SMALL,
            categories="bottle,can,mug",
        )
        generate(cfg, progress=False)
    mine, theirs = (load_end_samples(root, "train", n_points=64) for root in (data, other))
    union = EndSamples.concat([mine, theirs])
    np.testing.assert_array_equal(union.points[len(mine) :], theirs.points)
    np.testing.assert_array_equal(union.lying[: len(mine)], mine.lying)
    out = tmp_path / "both"
    sets = [x for item in [*TINY, "iterations=2"] for x in ("--set", item)]
    assert (
        main(["train-ends", "--data", str(data), str(other), "--out", str(out), "--quiet", *sets])
        == 0
    )
    assert load_checkpoint(out / "checkpoint.pt")["train_instances"] == len(mine) + len(theirs)
    longer = load_ends_config(None, [*TINY, "iterations=4"])
    with pytest.raises(InputError, match=f"trained on {len(union)} instances"):
        train_ends(longer, data, out, resume=True, progress=False)
    assert train_ends(longer, [data, other], out, resume=True, progress=False)["iterations"] == 4
    cached = load_ends_config(None, [*TINY, f"cache_root={tmp_path / 'cache'}"])
    with pytest.raises(InputError, match="cache_root=.* with 2 data roots"):
        train_ends(cached, [data, other], tmp_path / "cached", progress=False)


def test_end_network_files_are_checked_by_name(tmp_path):
    with pytest.raises(InputError, match=re.escape(f"{tmp_path / 'none.pt'}: file not found")):
        EndClassifier.from_file(tmp_path / "none.pt")
    save_checkpoint(tmp_path / "model.pt", {"kind": "something"})
    with pytest.raises(InputError, match=re.escape(f"{tmp_path / 'model.pt'}: not an ends.pt")):
        EndClassifier.from_file(tmp_path / "model.pt")
    net = EndNet(EndNetConfig(width=8, points=16))
    payload = {"kind": "ends", "model": net.state_dict(), "net": net.config.to_dict()}
    save_checkpoint(tmp_path / "cats.pt", {**payload, "categories": ["bottle"]})
    with pytest.raises(InputError, match="made for categories"):
        EndClassifier.from_file(tmp_path / "cats.pt")
    save_checkpoint(
        tmp_path / "wide.pt",
        {**payload, "net": {"width": 16, "points": 16}, "categories": list(END_CATEGORIES)},
    )
    with pytest.raises(InputError, match="do not fit"):
        EndClassifier.from_file(tmp_path / "wide.pt")


def test_the_bundled_end_network_loads_and_answers_for_each_category():
    classifier = EndClassifier.from_file()
    rng = np.random.default_rng(0)
    points = rng.normal(size=(300, 3)) * 0.02 + [0, 0, 0.8]
    colors = rng.integers(0, 256, (300, 3)).astype(np.uint8)
    for name in END_CATEGORIES:
        logit = classifier.turn_logit(name, points, colors, np.eye(3), [0, 0, 0.8], [0.05] * 3)
        assert np.isfinite(logit)
        again = classifier.turn_logit(name, points, colors, np.eye(3), [0, 0, 0.8], [0.05] * 3)
        assert again == logit  # deterministic under its seed
    with pytest.raises(InputError, match="'bowl' is not one of"):
        classifier.turn_logit("bowl", points, colors, np.eye(3), [0, 0, 0.8], [0.05] * 3)


def test_cli_trains_an_end_network_end_to_end(data, tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["train-ends", "--data", str(data), "--out", str(out), "--iterations", "2", "--quiet"]
    sets = [x for item in TINY for x in ("--set", item)]
    assert main([*args, *sets]) == 0
    assert "2 iterations" in capsys.readouterr().out
    assert EndClassifier.from_file(out / "ends.pt").config.width == 8
    assert main([*args, *sets]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert main([*args, "--set", "width"]) == 2

"""The Estimator, its input checks, the frame segmenters and the inference commands."""

import json
import pickle
import warnings

import cv2
import numpy as np
import pytest
import torch

from cass.datasets.generate import GenerateConfig, generate
from cass.datasets.instances import InstanceDataset
from cass.datasets.reader import NocsDataset
from cass.errors import InputError
from cass.geometry.boxes import center_on_box
from cass.geometry.projection import Intrinsics
from cass.inference.estimator import Estimator, SkippedObjectWarning, UntrainedCategoryWarning
from cass.inference.images import read_depth, read_rgb
from cass.inference.inputs import (
    DepthUnitWarning,
    check_depth_units,
    check_frame,
    object_input,
    resolve_intrinsics,
)
from cass.inference.pipeline import Pipeline, parse_refine
from cass.inference.records import Detection
from cass.inference.segmenters import GtSegmenter, PrecomputedSegmenter, make_segmenter
from cass.models import CassNet, ModelConfig
from cass.training.checkpoint import save_checkpoint

SMALL = Intrinsics(577.5 / 4, 577.5 / 4, 79.5, 59.5, 160, 120)
CATEGORIES = ["bottle", "bowl", "camera", "can", "laptop", "mug"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("infer_data")
    generate(
        GenerateConfig(out=str(root), split="test", frames=3, seed=3, intrinsics=SMALL),
        progress=False,
    )
    return root


def tiny_checkpoint(path, categories=CATEGORIES, crop=32):
    torch.manual_seed(0)
    cfg = ModelConfig.preset("tiny")
    net = CassNet(cfg)
    save_checkpoint(
        path,
        {
            "model": net.state_dict(),
            "model_config": cfg.to_dict(),
            "categories": list(categories),
            "config": {"data": {"crop_size": crop}},
        },
    )
    return path


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return tiny_checkpoint(tmp_path_factory.mktemp("model") / "model.pt")


def test_center_on_box_keeps_every_camera_point_and_centres_the_box():
    rng = np.random.default_rng(0)
    recon = rng.uniform([-0.02, -0.05, 0.0], [0.06, 0.03, 0.04], (200, 3))
    R = cv2.Rodrigues(np.array([0.3, -1.1, 0.4]))[0]
    t = np.array([0.1, -0.05, 0.8])
    t_box, size, centred = center_on_box(R, t, recon)
    np.testing.assert_allclose(centred @ R.T + t_box, recon @ R.T + t, atol=1e-12)
    np.testing.assert_allclose(centred.min(0), -centred.max(0), atol=1e-12)
    np.testing.assert_allclose(size, recon.max(0) - recon.min(0))


def test_frame_checks_name_the_problem():
    rgb = np.zeros((4, 6, 3), np.uint8)
    with pytest.raises(InputError, match=r"rgb is 6x4 but depth is 5x4"):
        check_frame(rgb, np.ones((4, 5), np.float32))
    with pytest.raises(InputError, match="uint8 RGB"):
        check_frame(rgb.astype(np.float32), np.ones((4, 6)))
    with pytest.raises(InputError, match="no valid"):
        check_frame(rgb, np.full((4, 6), np.nan))
    _, depth = check_frame(rgb, np.array([[np.nan, -1, 2, 0, 1, 1]] * 4))
    assert depth.dtype == np.float32 and depth.min() == 0.0
    with pytest.warns(DepthUnitWarning, match=r"median valid depth is 850 m.*--depth-scale"):
        check_depth_units(np.full((4, 6), 850.0, np.float32))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_depth_units(np.full((4, 6), 0.85, np.float32)) == pytest.approx(0.85)


def test_intrinsics_from_every_form():
    K = np.array([[600.0, 0, 320], [0, 610, 240], [0, 0, 1]])
    assert resolve_intrinsics(K, 640, 480).fy == 610
    assert resolve_intrinsics("real", 640, 480).fx == pytest.approx(591.0125)
    assert resolve_intrinsics("500,500,10,20", 30, 40).height == 40
    with pytest.raises(InputError, match="missing"):
        resolve_intrinsics(None, 640, 480)
    with pytest.raises(InputError, match="fx,fy,cx,cy"):
        resolve_intrinsics("500,500", 640, 480)
    with pytest.raises(InputError, match="3x3"):
        resolve_intrinsics(np.eye(2), 640, 480)


def test_object_input_is_the_training_item(data):
    """Inference crops exactly as training did (same crop pixels, same observed points)."""
    ds = InstanceDataset(data, "test", crop_size=32, cache="off")
    frames = NocsDataset(data, "test")
    item = ds[0]
    frame_name = item["frame"]
    record = next(r for r in frames if r.name == frame_name)
    row = int(np.flatnonzero(record.instance_ids == int(item["instance_id"]))[0])
    mask = record.instance_mask(row)
    from cass.datasets.item import InputSpec
    from cass.datasets.window import depth_to_mm

    spec = InputSpec(crop_size=32)
    mine = object_input(
        record.color,
        depth_to_mm(record.depth),
        mask,
        record.intrinsics.K,
        int(record.class_ids[row]),
        spec,
    )
    torch.testing.assert_close(mine["rgb"], item["rgb"])
    assert mine["bbox"].tolist() == item["bbox"].tolist()
    a = {tuple(p) for p in np.round(mine["points"].numpy(), 6).tolist()}
    b = {tuple(p) for p in np.round(item["points"].numpy(), 6).tolist()}
    assert a == b  # the same observed points (both take all of them, or the same pool)
    assert (
        object_input(
            record.color, depth_to_mm(record.depth), mask & False, record.intrinsics.K, 1, spec
        )
        is None
    )


def test_estimator_predicts_every_object_and_skips_an_empty_mask(data, model):
    est = Estimator.from_checkpoint(model, device="cpu")
    record = NocsDataset(data, "test")[0]
    dets = GtSegmenter()(record)
    empty = np.zeros_like(dets[0].mask)
    empty[0, 0] = True
    dets.insert(1, Detection(2, 0.4, empty))
    with pytest.warns(SkippedObjectWarning, match=r"detection 1 \(bowl.*skipped"):
        objects = est.predict(
            record.color,
            record.depth,
            record.intrinsics,
            detections=dets,
            pipeline=Pipeline(box="recon"),
        )
    assert len(objects) == len(dets) - 1
    for obj, det in zip(objects, [d for i, d in enumerate(dets) if i != 1], strict=True):
        assert obj.class_id == det.class_id and obj.mask is det.mask
        np.testing.assert_allclose(obj.R @ obj.R.T, np.eye(3), atol=1e-5)
        assert obj.recon.shape == (ModelConfig.preset("tiny").n_points, 3)
        np.testing.assert_allclose(obj.recon.min(0) + obj.recon.max(0), 0, atol=1e-6)
        np.testing.assert_allclose(obj.size, obj.recon.max(0) - obj.recon.min(0), rtol=1e-5)
        np.testing.assert_allclose(obj.recon_camera, obj.recon @ obj.R.T + obj.t, rtol=1e-6)
        assert obj.corners.shape == (8, 3)
        json.dumps(obj.to_json())
    again = est.predict(record.color, record.depth, record.intrinsics, detections=dets[:1])
    twice = est.predict(record.color, record.depth, record.intrinsics, detections=dets[:1])
    np.testing.assert_array_equal(twice[0].R, again[0].R)  # deterministic
    # alone or batched with the frame's other objects: the same network output up to float
    # rounding (the table plane, fitted around all the masks, may differ a little, and the
    # shape fit's descent would carry the rounding further)
    args = (record.color, record.depth, record.intrinsics)
    network = Pipeline(table="none", shape="network")
    alone = est.predict(*args, detections=dets[:1], pipeline=network)
    batched = est.predict(
        *args, detections=[d for i, d in enumerate(dets) if i != 1], pipeline=network
    )
    np.testing.assert_allclose(alone[0].R, batched[0].R, atol=1e-5)
    refined = est.predict(
        record.color,
        record.depth,
        record.intrinsics,
        detections=dets[:1],
        pipeline=Pipeline(refine="icp-scale", shape="network"),
    )
    base = est.predict(*args, detections=dets[:1], pipeline=Pipeline(shape="network"))[0]
    r = refined[0]
    if r.refined:  # ICP's scale is carried into the size and the reconstruction
        assert 0.7 <= r.scale <= 1.4
        np.testing.assert_allclose(r.size, base.size * r.scale, rtol=1e-6)
        np.testing.assert_allclose(r.recon, base.recon * r.scale, rtol=1e-5, atol=1e-7)
    else:  # a refusal leaves the network's estimate untouched
        assert r.scale == 1.0
        np.testing.assert_allclose(r.R, base.R, atol=1e-6)
        np.testing.assert_allclose(r.t, base.t, atol=1e-6)


def test_parse_refine_reads_a_mode_and_optional_categories():
    cats = ["bottle", "bowl", "camera", "can", "laptop", "mug"]
    assert parse_refine("none", cats) == ("none", None)
    assert parse_refine("icp", cats) == ("icp", None)
    assert parse_refine("icp-scale:laptop, bottle", cats) == ("icp-scale", frozenset({5, 1}))
    for bad, msg in (
        ("magic", "expected one of"),
        ("icp:", "a mode and categories"),
        ("none:mug", "a mode and categories"),
        ("icp:laptop,plate", "unknown category 'plate'; the model's are bottle"),
    ):
        with pytest.raises(InputError, match=msg):
            parse_refine(bad, cats)


def _frame_of_two_categories(data, model):
    """The model's estimator, the GT detections of the first test frame (its first object's
    category and at least one other) and the ``predict`` arguments of that frame."""
    est = Estimator.from_checkpoint(model, device="cpu")
    record = NocsDataset(data, "test")[0]
    dets = GtSegmenter()(record)
    assert len({d.class_id for d in dets}) > 1, "the test frame needs two categories"
    return est, dets, (record.color, record.depth, record.intrinsics)


def test_refine_for_some_categories_touches_only_their_objects(data, model, monkeypatch):
    import cass.inference.estimator as estimator_module

    calls = []

    def fake_refined(obj, observed, scale):  # records which objects ICP is run on
        calls.append((obj.class_id, scale))
        obj.refined = True
        return obj

    monkeypatch.setattr(estimator_module, "_refined", fake_refined)
    est, dets, args = _frame_of_two_categories(data, model)
    classes = [d.class_id for d in dets]
    first = classes[0]
    objects = est.predict(
        *args, detections=dets, pipeline=Pipeline(refine=f"icp-scale:{est.categories[first - 1]}")
    )
    assert calls == [(first, True)] * classes.count(first)
    assert [o.refined for o in objects] == [c == first for c in classes]
    calls.clear()
    est.predict(*args, detections=dets, pipeline=Pipeline(refine="icp"))
    assert calls == [(c, False) for c in classes]
    # "auto", the default: ICP on laptops for a model that has them, none without ...
    assert est.auto_refine == "icp:laptop" and est.resolve().refine == "icp:laptop"
    assert est.resolve(Pipeline(refine="icp", box="recon", shape="network")) == Pipeline(
        "icp",
        box="recon",
        shape="network",
        ends="network",  # the bundled end network's
    )
    with pytest.raises(InputError, match="unknown category 'plate'"):
        est.resolve(Pipeline(refine="icp:plate"))  # the model's categories are checked
    calls.clear()
    est.predict(*args, detections=dets)
    assert 5 in classes and calls == [(5, False)] * classes.count(5)
    no_laptop = [c for c in est.categories if c != "laptop"]
    assert Estimator(est.net, no_laptop, est.spec, "cpu").resolve().refine == "none"
    # ... or the one it was built with
    calls.clear()
    name = est.categories[first - 1]
    chosen = Estimator(est.net, est.categories, est.spec, "cpu", auto_refine=f"icp:{name}")
    chosen.predict(*args, detections=dets)
    assert calls == [(first, False)] * classes.count(first)
    with pytest.raises(InputError, match="unknown category 'plate'"):
        Estimator(est.net, est.categories, est.spec, "cpu", auto_refine="icp:plate")


def test_the_shape_fit_runs_on_the_categories_asked_and_moves_only_their_estimates(data, model):
    est, dets, args = _frame_of_two_categories(data, model)
    classes = [d.class_id for d in dets]
    first = classes[0]
    plain = est.predict(*args, detections=dets, pipeline=Pipeline(shape="network"))
    name = est.categories[first - 1]
    fitted = est.predict(*args, detections=dets, pipeline=Pipeline(shape=f"fit:{name}"))
    for a, b in zip(plain, fitted, strict=True):
        if a.class_id != first:  # untouched
            assert not b.shape_fitted
            np.testing.assert_array_equal(a.recon, b.recon)
            np.testing.assert_array_equal(a.R, b.R)
            continue
        assert b.shape_fitted and not a.shape_fitted  # a tiny model still finds some gain
        assert not np.array_equal(a.recon, b.recon)
        # the fitted cloud is centred on its own box (before the box grows) and the box holds it
        lo, hi = b.recon.min(0), b.recon.max(0)
        assert np.all(lo >= -b.size / 2 - 1e-5) and np.all(hi <= b.size / 2 + 1e-5)
        assert np.allclose(b.R.T @ b.R, np.eye(3), atol=1e-6)
    assert est.resolve().shape == "fit:camera,laptop"  # "auto", the default
    no_fit = [c for c in est.categories if c not in ("camera", "laptop")]
    assert Estimator(est.net, no_fit, est.spec, "cpu").resolve().shape == "network"
    with pytest.raises(InputError, match="unknown category 'plate'"):
        est.resolve(Pipeline(shape="fit:plate"))


def test_a_model_of_some_categories_keeps_their_nocs_ids(data, tmp_path, capsys):
    """Training on ``data.categories`` keeps NOCS class ids; inference and scoring follow."""
    from cass.categories import by_id
    from cass.cli import main

    record = NocsDataset(data, "test")[0]
    dets = GtSegmenter()(record)
    present = sorted({d.class_id for d in dets})
    assert len(present) >= 2, "the test frame needs two categories"
    kept = present[-1]  # not id 1: a one-category model's class id is its NOCS id
    name = by_id(kept).name
    path = tiny_checkpoint(tmp_path / "some.pt", [name])
    est = Estimator.from_checkpoint(path, device="cpu")
    assert est.class_ids == (kept,)
    assert parse_refine(f"icp:{name}", est.categories) == ("icp", frozenset({kept}))
    with pytest.warns(UntrainedCategoryWarning, match=r"not trained on \(.*; it knows " + name):
        objects = est.predict(record.color, record.depth, record.intrinsics, detections=dets)
    assert [o.class_id for o in objects] == [d.class_id for d in dets if d.class_id == kept]
    assert {o.category for o in objects} == {name}

    res = tmp_path / "infer_some"
    args = ["infer", str(data), "--checkpoint", str(path), "--device", "cpu", "--out", str(res)]
    with warnings.catch_warnings():
        warnings.simplefilter("error", SkippedObjectWarning)  # the split run silences them
        assert main([*args, "--overlays", "0", "--evaluate"]) == 0
    metrics = json.loads((res / "report" / "metrics.json").read_text())["metrics"]
    assert [c for c, row in metrics.items() if row is not None] == [name, "mean"]
    assert metrics["mean"] == metrics[name]
    capsys.readouterr()
    scored = ["evaluate", str(res / "results"), "--quiet", "--json"]
    assert main([*scored, str(tmp_path / "a.json")]) == 0
    every = json.loads((tmp_path / "a.json").read_text())["metrics"]
    assert every[by_id(present[0]).name] is not None  # its ground truth, never predicted
    assert every[by_id(present[0]).name]["IoU25"] == 0
    only = ["evaluate", str(res / "results"), "--quiet", "--categories", name]
    assert main([*only, "--json", str(tmp_path / "b.json")]) == 0
    assert json.loads((tmp_path / "b.json").read_text())["metrics"] == metrics
    capsys.readouterr()
    assert main([*only, "--object-errors"]) == 0  # the per-object table: the selection too
    table = capsys.readouterr().out.split("## Per-object errors")[1]
    assert f"| {name} |" in table and f"| {by_id(present[0]).name} |" not in table
    assert main([*only[:-1], "teapot"]) == 2
    assert "unknown category 'teapot'" in capsys.readouterr().err


def test_estimator_refuses_bad_inputs_and_checkpoints(data, model, tmp_path):
    est = Estimator.from_checkpoint(model, device="cpu")
    record = NocsDataset(data, "test")[0]
    det = GtSegmenter()(record)[0]
    with pytest.raises(InputError, match="class id 9"):
        est.predict(record.color, record.depth, "camera", [Detection(9, 1.0, det.mask)])
    with pytest.raises(InputError, match="mask is 3x2"):
        est.predict(record.color, record.depth, "camera", [Detection(1, 1.0, np.ones((2, 3)))])
    with pytest.raises(InputError, match="refine"):
        est.predict(record.color, record.depth, "camera", [det], pipeline=Pipeline(refine="magic"))
    with pytest.raises(InputError, match="detections or a segmenter"):
        est.predict(record.color, record.depth, "camera")
    other = tiny_checkpoint(tmp_path / "other.pt", ["bottle", "mug"])
    with pytest.raises(InputError, match=r"made for categories \['bottle', 'mug'\]"):
        Estimator.from_checkpoint(other, device="cpu", categories="all")
    broken = tmp_path / "broken.pt"
    broken.write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="broken.pt"):
        Estimator.from_checkpoint(broken, device="cpu")


def _spd_pickle(record):
    dets = GtSegmenter()(record)
    masks = np.stack([d.mask for d in dets], axis=2)
    return {
        "class_ids": np.array([d.class_id for d in dets]),
        "rois": np.stack([d.bbox for d in dets]),
        "scores": np.linspace(0.9, 0.5, len(dets)),
        "masks": masks,
    }


def test_precomputed_segmenter_reads_spd_and_dualposenet_pickles(data, tmp_path):
    record = NocsDataset(data, "test")[0]
    split, scene, frame = record.name.split("/")
    spd = _spd_pickle(record)
    (tmp_path / "spd").mkdir()
    with open(tmp_path / "spd" / f"results_{split}_{scene}_{frame}.pkl", "wb") as f:
        pickle.dump(spd, f)
    dets = PrecomputedSegmenter(tmp_path / "spd")(record)
    assert [d.class_id for d in dets] == spd["class_ids"].tolist()
    np.testing.assert_array_equal(dets[0].mask, spd["masks"][:, :, 0])
    dpn = {
        "pred_class_ids": spd["class_ids"],
        "pred_bboxes": spd["rois"],
        "pred_scores": spd["scores"],
        "pred_masks": spd["masks"],
    }
    (tmp_path / "dpn" / split).mkdir(parents=True)
    with open(tmp_path / "dpn" / split / f"results_{split}_{scene}_{frame}.pkl", "wb") as f:
        pickle.dump(dpn, f)
    again = make_segmenter(f"precomputed:{tmp_path / 'dpn'}")(record)
    assert [d.score for d in again] == pytest.approx(spd["scores"].tolist())
    with pytest.raises(InputError, match="no result for frame"):
        PrecomputedSegmenter(tmp_path / "dpn")(NocsDataset(data, "test")[1])
    with open(tmp_path / "spd" / f"results_{split}_{scene}_{frame}.pkl", "wb") as f:
        pickle.dump({"boxes": 1}, f)
    with pytest.raises(InputError, match="neither SPD"):
        PrecomputedSegmenter(tmp_path / "spd")(record)
    with pytest.raises(InputError, match="--segmenter 'mrcnn'"):
        make_segmenter("mrcnn")


def test_image_readers_name_the_file(tmp_path):
    rgb = np.random.default_rng(0).integers(0, 255, (6, 8, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "c.png"), rgb[..., ::-1])
    np.testing.assert_array_equal(read_rgb(tmp_path / "c.png"), rgb)
    depth = np.full((6, 8), 812, np.uint16)
    cv2.imwrite(str(tmp_path / "d.png"), depth)
    assert read_depth(tmp_path / "d.png")[0, 0] == pytest.approx(0.812)
    np.save(tmp_path / "d.npy", np.full((6, 8), 0.5, np.float32))
    assert read_depth(tmp_path / "d.npy", 1.0)[0, 0] == 0.5
    cv2.imwrite(str(tmp_path / "d8.png"), depth.astype(np.uint8))
    with pytest.raises(InputError, match="d8.png: 8-bit"):
        read_depth(tmp_path / "d8.png")
    with pytest.raises(InputError, match="nope.png: file not found"):
        read_rgb(tmp_path / "nope.png")
    (tmp_path / "bad.png").write_bytes(b"garbage")
    with pytest.raises(InputError, match="bad.png: not a readable image"):
        read_rgb(tmp_path / "bad.png")


def test_cli_predict_infer_evaluate_and_demo(data, model, tmp_path, capsys):
    from cass.cli import main

    record = NocsDataset(data, "test")[0]
    split, scene, frame = record.name.split("/")
    folder = data / split / scene
    pkl = tmp_path / "mrcnn.pkl"
    with open(pkl, "wb") as f:
        pickle.dump(_spd_pickle(record), f)
    out = tmp_path / "predict"
    args = [
        "predict",
        "--rgb",
        str(folder / f"{frame}_color.png"),
        "--depth",
        str(folder / f"{frame}_depth.png"),
        "--intrinsics",
        f"{SMALL.fx},{SMALL.fy},{SMALL.cx},{SMALL.cy}",
        "--checkpoint",
        str(model),
        "--segmenter",
        f"precomputed:{pkl}",
        "--device",
        "cpu",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    report = json.loads((out / "detections.json").read_text())
    assert len(report["objects"]) == len(record.class_ids)
    assert all(isinstance(o["shape_fitted"], bool) for o in report["objects"])
    assert report["score"] == "detection"  # --score auto: precomputed detections keep theirs
    for name in ("overlay.png", "scene.ply", "masks.png", "results_predict.pkl"):
        assert (out / name).is_file(), name
    # wrong-size depth: a clear one-line error, exit code 2
    small = tmp_path / "small_depth.png"
    cv2.imwrite(str(small), np.full((10, 10), 800, np.uint16))
    bad = args.copy()
    bad[bad.index("--depth") + 1] = str(small)
    assert main(bad) == 2
    assert "10x10" in capsys.readouterr().err
    # millimetres declared as metres: one warning, naming the file and the scale
    metres = args.copy()
    metres[metres.index("--out") + 1] = str(tmp_path / "predict_m")
    with pytest.warns(DepthUnitWarning) as caught:
        assert main([*metres, "--depth-scale", "1"]) == 0
    units = [w for w in caught if issubclass(w.category, DepthUnitWarning)]
    assert len(units) == 1
    assert f"{frame}_depth.png (scale 1)" in str(units[0].message)

    res = tmp_path / "infer"
    assert (
        main(
            [
                "infer",
                str(data),
                "--split",
                "test",
                "--checkpoint",
                str(model),
                "--device",
                "cpu",
                "--out",
                str(res),
                "--overlays",
                "1",
            ]
        )
        == 0
    )
    assert len(list((res / "results").glob("results_*.pkl"))) == 3
    assert len(list((res / "overlays").glob("*.png"))) == 1
    assert (
        main(["evaluate", str(res / "results"), "--quiet", "--json", str(tmp_path / "m.json")]) == 0
    )
    metrics = json.loads((tmp_path / "m.json").read_text())["metrics"]["mean"]
    assert 0 <= metrics["IoU25"] <= 100
    capsys.readouterr()
    again = ["infer", str(data), "--checkpoint", str(model), "--out", str(res), "--overlays", "1"]
    assert main(again) == 0
    assert "(3 already done)" in capsys.readouterr().out
    # results made with other settings never pass for this run's
    assert main([*again, "--refine", "icp"]) == 2
    err = capsys.readouterr().err
    assert "holds 3 results, but they were made with refine 'icp:laptop', this run has 'icp'" in err
    assert main([*again, "--score", "detection"]) == 2
    assert "score 'joint', this run has 'detection'" in capsys.readouterr().err
    assert main([*again, "--shape", "network"]) == 2  # "auto" is recorded as what it ran
    assert "shape 'fit:camera,laptop', this run has 'network'" in capsys.readouterr().err
    assert main([*again, "--shape", "fit:plate"]) == 2
    assert "shape 'fit:plate': unknown category 'plate'" in capsys.readouterr().err
    assert main([*again, "--ends", "depth"]) == 2
    assert "ends 'network', this run has 'depth'" in capsys.readouterr().err
    from cass.inference.pipeline import PIPELINE_REVISION
    from cass.pretrained import ends_path

    settings = json.loads((res / "settings.json").read_text())
    assert settings["ends"] == "network" and settings["end_network"] == str(ends_path())
    assert len(settings["end_network_sha256"]) == 64
    assert main([*again, "--end-network", str(tmp_path / "no_ends.pt")]) == 2
    assert "no_ends.pt: file not found" in capsys.readouterr().err
    assert main([*again, "--ends", "depth", "--end-network", str(tmp_path / "e.pt")]) == 2
    assert "e.pt: not used with --ends depth" in capsys.readouterr().err
    (res / "settings.json").write_text(json.dumps({**settings, "pipeline": 1}))  # older steps
    assert main(again) == 2
    assert f"made with pipeline 1, this run has {PIPELINE_REVISION}" in capsys.readouterr().err
    (res / "settings.json").unlink()  # a folder of an older cass: how it was made is unknown
    assert main(again) == 2
    assert "no readable settings.json" in capsys.readouterr().err

    assert (
        main(
            [
                "demo",
                "--out",
                str(tmp_path / "demo"),
                "--frames",
                "2",
                "--checkpoint",
                str(model),
                "--segmenters",
                "gt",
                "--device",
                "cpu",
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "IoU25" in printed and "rot(deg)" in printed
    assert len(list((tmp_path / "demo" / "gt" / "overlays").glob("*.png"))) == 2
    # the demo replaces its own results when a setting changes
    demo = ["demo", "--out", str(tmp_path / "demo"), "--frames", "2", "--checkpoint", str(model)]
    assert main([*demo, "--segmenters", "gt", "--device", "cpu", "--refine", "icp"]) == 0
    summary = json.loads((tmp_path / "demo" / "gt" / "summary.json").read_text())
    assert summary["refine"] == "icp" and summary["frames_reused"] == 0
    assert (
        main([*demo, "--segmenters", "gt", "--device", "cpu", "--table", "none", "--box", "recon"])
        == 0
    )
    summary = json.loads((tmp_path / "demo" / "gt" / "summary.json").read_text())
    assert summary["table"] == "none" and summary["score"] == "joint" and summary["box"] == "recon"
    ends = str(ends_path())
    assert main([*demo, "--segmenters", "gt", "--device", "cpu", "--end-network", ends]) == 0
    settings = json.loads((tmp_path / "demo" / "gt" / "settings.json").read_text())
    assert settings["ends"] == "network" and settings["end_network"] == ends
    capsys.readouterr()
    assert main([*demo, "--ends", "depth", "--end-network", ends]) == 2
    assert "not used with --ends depth" in capsys.readouterr().err
    assert main(["demo", "--threads", "0", "--out", str(tmp_path / "demo")]) == 2
    assert "--threads 0" in capsys.readouterr().err


def test_icp_points_are_the_masks_back_projected_depth():
    from cass.geometry.projection import backproject
    from cass.inference.estimator import _observed_points

    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 1.0, (48, 64)).astype(np.float32)
    mask = np.zeros((48, 64), bool)
    mask[10:20, 30:50] = True
    K = np.array([[100.0, 0, 31.5], [0, 100.0, 23.5], [0, 0, 1]])
    full, full_pixels = backproject(depth, K, mask)
    points, pixels = _observed_points(depth, K, mask, 10**6, 0)
    np.testing.assert_allclose(points, full, atol=1e-12)
    np.testing.assert_array_equal(pixels, full_pixels)  # frame pixels, not the box's
    some, some_pixels = _observed_points(depth, K, mask, 50, 0)
    assert len(some) == 50 and len({tuple(p) for p in some}) == 50
    assert mask[some_pixels[:, 0], some_pixels[:, 1]].all()


def test_joint_score_is_the_detection_score_times_the_pose_confidence(data, tmp_path):
    torch.manual_seed(0)
    cfg = ModelConfig.preset("tiny").to_dict() | {"pose_head": "dense"}
    net = CassNet(ModelConfig.from_dict(cfg))
    path = tmp_path / "dense.pt"
    save_checkpoint(
        path,
        {
            "model": net.state_dict(),
            "model_config": cfg,
            "categories": CATEGORIES,
            "config": {"data": {"crop_size": 32}},
        },
    )
    est = Estimator.from_checkpoint(path, device="cpu")
    record = NocsDataset(data, "test")[0]
    dets = [
        Detection(d.class_id, 0.5 + 0.1 * i, d.mask) for i, d in enumerate(GtSegmenter()(record))
    ]
    args = (record.color, record.depth, record.intrinsics)
    joint = est.predict(*args, detections=dets)
    alone = est.predict(*args, detections=dets, pipeline=Pipeline(score="detection"))
    for j, a, det in zip(joint, alone, dets, strict=True):
        assert 0 < j.pose_confidence < 1 and j.pose_confidence == a.pose_confidence
        assert j.detection_score == a.detection_score == a.score == pytest.approx(det.score)
        assert j.score == pytest.approx(det.score * j.pose_confidence)
        np.testing.assert_array_equal(j.R, a.R)  # the score changes nothing else
        assert j.to_json()["pose_confidence"] == pytest.approx(j.pose_confidence, abs=1e-6)
    with pytest.raises(InputError, match="score='best'"):
        est.predict(*args, detections=dets, pipeline=Pipeline(score="best"))


def test_border_inputs_reach_the_network_only_for_objects_near_the_image_edge(data, tmp_path):
    from cass.datasets.window import depth_to_mm
    from cass.training.checkpoint import init_from_checkpoint

    torch.manual_seed(0)
    base = ModelConfig.preset("tiny").to_dict() | {"pose_head": "dense"}
    paths = {}
    for name, extra in (("plain", {}), ("border", {"border_inputs": True})):
        cfg = base | extra
        net = CassNet(ModelConfig.from_dict(cfg))
        if extra:  # the plain model's weights, widened; then weights on the border inputs
            init_from_checkpoint(net, paths["plain"], list(CATEGORIES))
            with torch.no_grad():
                net.pose_head.translation[0].weight[:, -8:] = 0.5
        paths[name] = tmp_path / f"{name}.pt"
        save_checkpoint(
            paths[name],
            {
                "model": net.state_dict(),
                "model_config": cfg,
                "categories": CATEGORIES,
                "config": {"data": {"crop_size": 32}},
            },
        )
    plain, border = (Estimator.from_checkpoint(paths[k], device="cpu") for k in ("plain", "border"))
    raw = Pipeline.network()
    near_seen = far_seen = 0
    for record in NocsDataset(data, "test"):
        dets = GtSegmenter()(record)
        args = (record.color, record.depth, record.intrinsics)
        for i, (a, b, det) in enumerate(
            zip(
                plain.predict(*args, detections=dets, pipeline=raw),
                border.predict(*args, detections=dets, pipeline=raw),
                dets,
                strict=True,
            )
        ):
            # the input predict builds for this object (seed 0 + its index)
            depth_mm, K = depth_to_mm(record.depth), record.intrinsics.K
            item = object_input(record.color, depth_mm, det.mask, K, det.class_id, border.spec, i)
            near = bool(item["border"].max() > 0)
            np.testing.assert_array_equal(a.recon, b.recon)  # the shape branch has no inputs
            if near:
                near_seen += 1
                assert not np.allclose(a.t, b.t)
            else:
                far_seen += 1
                np.testing.assert_allclose(a.t, b.t, atol=1e-6)
    assert near_seen and far_seen


def test_table_level_sets_objects_on_the_plane_and_none_leaves_them(data, model):
    from cass.inference.table import fit_table_plane

    est = Estimator.from_checkpoint(model, device="cpu")
    record = NocsDataset(data, "test")[0]
    dets = GtSegmenter()(record)
    args = (record.color, record.depth, record.intrinsics)
    raw = est.predict(*args, detections=dets, pipeline=Pipeline(table="none", box="recon"))
    snapped = est.predict(*args, detections=dets, pipeline=Pipeline(table="level", box="recon"))
    plane = fit_table_plane(record.depth, record.intrinsics.K, [d.mask for d in dets], 0)
    assert plane is not None and any(o.rest for o in snapped)
    for r, s in zip(raw, snapped, strict=True):
        assert r.rest is None
        np.testing.assert_array_equal(r.t, s.t)  # only the rotation turns
        cos = abs(s.R[:, 1] @ plane.normal)
        if s.rest == "standing":
            assert cos == pytest.approx(1, abs=1e-6)
        elif s.rest == "lying":
            assert cos == pytest.approx(0, abs=1e-6)
        else:
            np.testing.assert_array_equal(r.R, s.R)
        assert s.to_json()["rest"] == s.rest
    with pytest.raises(InputError, match="table='floor'"):
        est.predict(*args, detections=dets, pipeline=Pipeline(table="floor"))


@pytest.mark.parametrize("ends", ["depth", "network"])
def test_table_snap_changes_lying_bottles_cans_and_mugs_and_turns_mugs_only(data, model, ends):
    from cass.categories import by_id
    from cass.inference.handle import HANDLE_MAX_TURN_DEG
    from cass.inference.table import fit_table_plane

    est = Estimator.from_checkpoint(model, device="cpu")
    checked = 0
    for record in NocsDataset(data, "test"):
        dets = GtSegmenter()(record)
        args = (record.color, record.depth, record.intrinsics)
        level = est.predict(*args, detections=dets, pipeline=Pipeline(table="level", box="recon"))
        snap = est.predict(*args, detections=dets, pipeline=Pipeline(box="recon", ends=ends))
        plane = fit_table_plane(record.depth, record.intrinsics.K, [d.mask for d in dets], 0)
        for lv, sn in zip(level, snap, strict=True):
            assert sn.rest == lv.rest and sn.to_json()["flipped"] == sn.flipped
            assert sn.to_json()["handle_turned"] == sn.handle_turned
            if sn.rest == "lying" and by_id(sn.class_id).symmetry == "y":
                checked += 1  # still lying on the plane; the box moved by what ICP moved it
                assert sn.R[:, 1] @ plane.normal == pytest.approx(0, abs=1e-6)
                assert np.linalg.norm(sn.t - lv.t) < 0.05
                if not sn.flipped:  # the same end: ICP turned it by a little
                    assert sn.R[:, 1] @ lv.R[:, 1] > 0.9
            elif sn.category == "mug" and (sn.flipped or sn.handle_turned):
                assert sn.rest in ("standing", "lying") and (sn.rest == "lying" or not sn.flipped)
                # a lying mug's other end: the half turn about its own x axis (no ICP)
                start = lv.R @ np.diag([1.0, -1.0, -1.0]) if sn.flipped else lv.R
                np.testing.assert_allclose(sn.R[:, 1], start[:, 1], atol=1e-9)  # then turned
                turn = np.degrees(np.arccos(np.clip(sn.R[:, 0] @ start[:, 0], -1, 1)))
                assert turn <= HANDLE_MAX_TURN_DEG + 1e-6  # about its own axis, by a little
                assert np.linalg.norm(sn.t - lv.t) < 0.05
            else:
                assert not sn.flipped
                np.testing.assert_array_equal(sn.R, lv.R)
                np.testing.assert_array_equal(sn.t, lv.t)
    assert checked > 0  # (the untrained model lays some bottles and cans down)


def test_a_lying_bottle_or_can_is_laid_on_the_end_the_end_network_says(data, model):
    """Told "turn it", each lying bottle or can ends on the other end of its levelled pose;
    told "keep it", on the same end (ICP turns it by a little either way)."""

    class Stub:
        source = "<stub>"

        def __init__(self, answer):
            self.answer = answer

        def turn_logit(self, *args, **kwargs):
            return self.answer

    est = Estimator.from_checkpoint(model, device="cpu", end_network=False)
    checked = 0
    for record in NocsDataset(data, "test"):
        dets = GtSegmenter()(record)
        args = (record.color, record.depth, record.intrinsics)
        level = est.predict(*args, detections=dets, pipeline=Pipeline(table="level", box="recon"))
        for answer in (1.0, -1.0):
            est.end_network = Stub(answer)
            snap = est.predict(*args, detections=dets, pipeline=Pipeline(box="recon"))
            for lv, sn in zip(level, snap, strict=True):
                if sn.rest != "lying" or sn.category not in ("bottle", "can"):
                    continue  # (a lying bowl keeps the depth's check)
                checked += 1
                assert sn.flipped == (answer > 0)
                assert np.sign(sn.R[:, 1] @ lv.R[:, 1]) == -np.sign(answer)
                assert abs(sn.R[:, 1] @ lv.R[:, 1]) > 0.9
        est.end_network = None
    assert checked > 0


@pytest.fixture(scope="module")
def lying_mug(tmp_path_factory):
    """A rendered frame of a standing mug and a lying one, its ground-truth detections, and
    a stand-in for the network that answers each mug's true pose and shape, the lying one
    turned to its other end (the half turn about its own x axis, the error the network
    makes most)."""
    from cass.datasets.model_points import ModelPointSource
    from cass.geometry.rest_pose import tilt_from_table

    root = tmp_path_factory.mktemp("mugs")
    cfg = GenerateConfig(
        out=str(root), split="test", frames=1, seed=6, intrinsics=SMALL, categories="mug"
    )
    generate(cfg, progress=False)
    ds = NocsDataset(root, "test")
    record = ds[0]
    T = record.T_cam_obj
    tilt = tilt_from_table(T[:, :3, :3], record.class_ids)
    assert np.round(tilt).tolist() == [0.0, 90.0] and record.handle_visibility.all()
    clouds = ModelPointSource(root, "test", ds.kind)
    dets = GtSegmenter()(record)
    rows = [int(np.flatnonzero(record.instance_ids == d.instance_id)[0]) for d in dets]
    wrong = np.diag([1.0, -1.0, -1.0])  # the lying mug's other end

    def network(items):
        R = np.stack([T[r, :3, :3] @ (wrong if tilt[r] > 45 else np.eye(3)) for r in rows])
        recon = [clouds.metric_points(record, r) for r in rows]
        m = min(len(c) for c in recon)
        return {
            "R": R.astype(np.float32),
            "t": np.stack([T[r, :3, 3] for r in rows]).astype(np.float32),
            "recon": np.stack([c[:m] for c in recon]),
            "confidence": np.ones(len(rows), np.float32),
        }

    return record, dets, [(T[r], tilt[r]) for r in rows], network


@pytest.mark.parametrize("ends", ["depth", "network"])
def test_a_lying_mug_given_its_other_end_is_turned_back_by_the_snap(
    lying_mug, model, monkeypatch, ends
):
    """The pipeline turns the lying mug back, whether the bundled end network or the depth
    tells the ends apart (the network case is a check of the bundled ends.pt on this one
    rendered mug: a retrained one may answer otherwise)."""
    record, dets, truth, network = lying_mug
    est = Estimator.from_checkpoint(model, device="cpu")
    monkeypatch.setattr(est, "_run", network)
    args = (record.color, record.depth, record.intrinsics)
    objects = est.predict(*args, detections=dets, pipeline=Pipeline(ends=ends))
    for obj, (T, tilt) in zip(objects, truth, strict=True):
        angle = np.degrees(np.arccos(np.clip((np.trace(obj.R.T @ T[:3, :3]) - 1) / 2, -1, 1)))
        assert obj.rest == ("lying" if tilt > 45 else "standing")
        assert obj.flipped == (tilt > 45)
        assert angle < 5, (obj.rest, angle)


def test_the_end_network_is_asked_about_lying_objects_only_and_obeyed(
    lying_mug, model, monkeypatch
):
    from cass.ends import LOOK_ALIKE

    record, dets, truth, network = lying_mug

    class Stub:
        """Says "turn it" (or not) to everything, and notes what it was asked."""

        source = "<stub>"

        def __init__(self, answer):
            self.answer, self.asked = answer, []

        def turn_logit(self, category, points, colors, R, t, size, seed=0):
            self.asked.append((category, len(points), colors.dtype, R.copy()))
            return self.answer

    args = (record.color, record.depth, record.intrinsics)
    level = Estimator.from_checkpoint(model, device="cpu", end_network=False)
    monkeypatch.setattr(level, "_run", network)
    levelled = level.predict(*args, detections=dets, pipeline=Pipeline(table="level"))
    for answer in (1.0, -1.0):
        stub = Stub(answer)
        est = Estimator.from_checkpoint(model, device="cpu", end_network=False)
        est.end_network = stub
        monkeypatch.setattr(est, "_run", network)
        objects = est.predict(*args, detections=dets)  # ends="auto": the estimator's network
        lying = [j for j, (_, tilt) in enumerate(truth) if tilt > 45]
        assert len(stub.asked) == len(lying) == 1  # the standing mug is not asked about
        category, n, dtype, R_asked = stub.asked[0]
        assert category == "mug" and n > 0 and dtype == np.uint8
        j = lying[0]
        np.testing.assert_allclose(R_asked, levelled[j].R, atol=1e-9)  # the pose on the table
        assert objects[j].flipped == (answer > 0)
        expected = levelled[j].R @ LOOK_ALIKE if answer > 0 else levelled[j].R
        # then only the handle turn about the mug's own axis
        np.testing.assert_allclose(objects[j].R[:, 1], expected[:, 1], atol=1e-9)
    with pytest.raises(InputError, match="no end network"):
        level.predict(*args, detections=dets, pipeline=Pipeline(ends="network"))
    assert level.resolve().ends == "depth"


def test_grown_boxes_hold_the_observed_points_and_keep_the_reconstruction_in_place(data, model):
    from scipy.spatial import cKDTree

    from cass.inference.estimator import ICP_POINTS, _observed_points
    from cass.inference.pipeline import BOX_NEAR_M, BOX_PERCENTILE

    est = Estimator.from_checkpoint(model, device="cpu")
    record = NocsDataset(data, "test")[0]
    dets = GtSegmenter()(record)
    args = (record.color, record.depth, record.intrinsics)
    recon_box = est.predict(*args, detections=dets, pipeline=Pipeline(box="recon"))
    grown = est.predict(*args, detections=dets)  # box="grow" is the default
    assert any(g.grown for g in grown)
    for j, (r, g) in enumerate(zip(recon_box, grown, strict=True)):
        np.testing.assert_array_equal(r.R, g.R)  # the pose turns no further
        assert np.all(g.size >= r.size) and g.grown == bool(np.any(g.size > r.size + 1e-6))
        np.testing.assert_allclose(g.recon_camera, r.recon_camera, atol=1e-6)
        # the grown box holds the percentiles of the observed points near the reconstruction
        observed, _ = _observed_points(record.depth, record.intrinsics.K, g.mask, ICP_POINTS, j)
        near = cKDTree(r.recon_camera).query(observed)[0] <= BOX_NEAR_M
        if near.any():  # (the tiny model's reconstruction may miss every point)
            local = (observed[near] - g.t) @ g.R
            for q, side in ((BOX_PERCENTILE, -1), (100 - BOX_PERCENTILE, 1)):
                assert np.all(side * np.percentile(local, q, axis=0) <= g.size / 2 + 1e-7)
        assert g.to_json()["grown"] == g.grown
    with pytest.raises(InputError, match="box='tight'"):
        est.predict(*args, detections=dets, pipeline=Pipeline(box="tight"))


def test_only_points_near_the_reconstruction_grow_the_box():
    from cass.inference.estimator import _grow_box
    from cass.inference.pipeline import BOX_NEAR_M
    from cass.inference.records import ObjectEstimate

    # a reconstruction filling the cube [-5 cm, 5 cm]^3, posed 1 m in front of the camera
    grid = np.linspace(-0.05, 0.05, 11)
    recon = np.stack(np.meshgrid(grid, grid, grid), -1).reshape(-1, 3)
    t = np.array([0.0, 0.0, 1.0])

    def grown(observed):
        obj = ObjectEstimate(
            class_id=2, score=1.0, R=np.eye(3), t=t.copy(), size=np.full(3, 0.1),
            recon=recon.astype(np.float32), mask=np.ones((2, 2), bool), n_points=len(observed),
        )  # fmt: skip
        _grow_box(obj, np.asarray(observed) + t)
        return obj

    inside = recon[::7]
    reach = grown([*inside, *[[0.065, 0.0, 0.0]] * 40])  # 1.5 cm past +x: the object is longer
    assert reach.grown and reach.size[0] == pytest.approx(0.115, abs=1e-6)
    np.testing.assert_allclose(reach.size[1:], 0.1, atol=1e-6)
    np.testing.assert_allclose(reach.t, t + [0.0075, 0, 0], atol=1e-6)
    leak = grown([*inside, *[[0.0, 0.0, 0.05 + 2 * BOX_NEAR_M]] * 40])  # background behind it
    assert not leak.grown
    np.testing.assert_allclose(leak.size, 0.1, atol=1e-6)
    np.testing.assert_array_equal(leak.t, t)

"""The bundled model and segmenter load and work on a fresh frame of unseen instances."""

import numpy as np
import pytest
import torch

from cass.categories import CATEGORIES
from cass.datasets.generate import GenerateConfig, generate
from cass.datasets.reader import NocsDataset
from cass.inference.estimator import Estimator
from cass.inference.segmenters import BuiltinFrameSegmenter, GtSegmenter
from cass.pretrained import model_path, segmenter_path
from cass.segmentation.category_net import CategoryNetConfig


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    root = tmp_path_factory.mktemp("bundled")
    generate(GenerateConfig(out=str(root), split="test", frames=1, seed=11), progress=False)
    return NocsDataset(root, "test")[0]


def test_bundled_files_are_small_enough_to_live_in_the_repository():
    total = model_path().stat().st_size + segmenter_path().stat().st_size
    assert total <= 25 * 2**20


def test_bundled_segmenter_finds_the_objects(frame):
    torch.set_num_threads(1)
    dets = BuiltinFrameSegmenter(device="cpu")(frame)
    assert dets and all(0 <= d.score <= 1 for d in dets)
    assert [d.score for d in dets] == sorted((d.score for d in dets), reverse=True)
    best = []
    for gt in GtSegmenter()(frame):
        ious = [(gt.mask & d.mask).sum() / (gt.mask | d.mask).sum() for d in dets]
        best.append(max(ious))
    assert max(best) > 0.7  # the largest objects at least are segmented well
    for d in dets:  # named by the category network, every category scored
        np.testing.assert_allclose(d.class_scores.sum(), 1.0, rtol=1e-5)
        assert d.class_id == int(np.argmax(d.class_scores)) + 1


def test_bundled_segmenter_is_what_the_documented_command_trains():
    from pathlib import Path

    from cass.segmentation.config import load_segmenter_config, segmenter_config_to_dict
    from cass.segmentation.export import read_segmenter

    cfg = segmenter_config_to_dict(
        load_segmenter_config(Path(__file__).parents[1] / "configs" / "segmenter.yaml")
    )
    shipped = read_segmenter(segmenter_path())
    for section in ("input", "post"):
        assert shipped[section] == cfg[section], section
    assert shipped["net"] == cfg["model"] and shipped["iterations"] == cfg["schedule"]["iterations"]
    assert shipped["score_threshold"] == cfg["score_threshold"]
    category = shipped["category"]
    assert category["net"]["width"] == cfg["category"]["width"]
    assert category["net"]["points"] == cfg["category"]["points"]
    assert CategoryNetConfig.from_dict(category["net"]).table == cfg["category"]["table"]
    assert category["prob_weight"] == cfg["category"]["prob_weight"]
    assert category["peak_weight"] == cfg["category"]["peak_weight"]


def test_bundled_model_estimates_plausible_poses(frame):
    torch.set_num_threads(1)
    est = Estimator.from_checkpoint(device="cpu")
    assert est.categories == [c.name for c in CATEGORIES]
    assert est.auto_refine == "icp:laptop" == est.resolve().refine
    objects = est.predict(frame.color, frame.depth, frame.intrinsics, GtSegmenter()(frame))
    assert len(objects) == len(frame.class_ids)
    T = frame.T_cam_obj
    for obj, gt_t in zip(objects, T[:, :3, 3], strict=True):
        assert np.isfinite(obj.R).all() and np.isfinite(obj.recon).all()
        assert np.all((obj.size > 0.01) & (obj.size < 0.8))
        assert np.linalg.norm(obj.t - gt_t) < 0.1  # within 10 cm of the truth


def test_cpu_dense_config_trains_the_bundled_models_architecture():
    from pathlib import Path

    from cass.models import ModelConfig
    from cass.training.checkpoint import load_checkpoint
    from cass.training.config import load_config
    from cass.training.trainer import build_model

    config = Path(__file__).parents[1] / "configs" / "cpu_dense.yaml"
    _, model_config = build_model(load_config(config, ["data.root=unused"]))
    # as configs: keys added since the bundled model was saved take their defaults
    bundled = ModelConfig.from_dict(load_checkpoint(model_path())["model_config"])
    assert ModelConfig.from_dict(model_config) == bundled

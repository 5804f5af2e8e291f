"""evaluate_segmenter and its report on a tiny generated split, with segmenters that return
the ground truth (exactly, or with bottles labelled as cans)."""

import json

import numpy as np
import pytest

from cass.categories import by_name
from cass.datasets.generate import GenerateConfig, generate
from cass.datasets.reader import NocsDataset
from cass.geometry.projection import Intrinsics
from cass.inference.records import Detection
from cass.segmentation import evaluate_segmenter
from cass.segmentation.evaluate import write_report

SMALL = Intrinsics(577.5 / 4, 577.5 / 4, 79.5, 59.5, 160, 120)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("seg_eval")
    cfg = GenerateConfig(
        out=str(root), split="val", frames=4, seed=11, frames_per_scene=2, intrinsics=SMALL
    )
    generate(cfg, progress=False)
    return root


class Oracle:
    """The ground truth of the frames of a split as detections, score 1; ``relabel`` maps
    class ids."""

    score_threshold = 0.3

    def __init__(self, root, split, relabel=None):
        ds = NocsDataset(root, split)
        self.frames = {ds[i].color.tobytes(): ds[i] for i in range(len(ds))}
        self.relabel = relabel or {}

    def __call__(self, rgb, depth, score_threshold=None):
        rec = self.frames[rgb.tobytes()]
        return [
            Detection(self.relabel.get(int(c), int(c)), 1.0, rec.instance_mask(k))
            for k, c in enumerate(rec.class_ids)
        ]


def ground_truth(root, split):
    ds = NocsDataset(root, split)
    classes = np.concatenate([ds[i].class_ids for i in range(len(ds))])
    areas = np.array(
        [ds[i].instance_mask(k).sum() for i in range(len(ds)) for k in range(len(ds[i].class_ids))]
    )
    return classes, areas


def test_the_ground_truth_scores_perfectly(data, tmp_path):
    classes, areas = ground_truth(data, "val")
    r = evaluate_segmenter(Oracle(data, "val"), data, "val")
    assert r["frames"] == 4 and r["mean"]["AP"] == 1.0 and r["agnostic"]["AP"] == 1.0
    assert r["mean"]["precision"] == r["mean"]["recall"] == 1.0
    c = r["confusion"]
    counts = np.array(c["counts"])
    assert counts.sum() == len(classes) and np.trace(counts) == len(classes)
    assert set(c["false_positives"].values()) == {0}
    assert sum(b["n"] for b in r["recall_by_area"]) == len(classes)
    assert all(b["recall"] == 1.0 for b in r["recall_by_area"] if b["n"])
    assert r["aims"]["n_400px"] == int((areas >= 400).sum())
    path = write_report(r, tmp_path)
    assert json.loads(path.read_text())["agnostic"]["AP50"] == 1.0
    assert (tmp_path / "segmenter_confusion.png").stat().st_size > 1000


def test_wrong_classes_lower_the_class_aware_scores_only(data):
    classes, _ = ground_truth(data, "val")
    can, mug = by_name("can").id, by_name("mug").id
    assert (classes == can).any()
    r = evaluate_segmenter(Oracle(data, "val", {can: mug}), data, "val")  # cans called mugs
    assert r["agnostic"]["AP"] == 1.0 and r["agnostic"]["recall"] == 1.0
    assert r["mean"]["recall"] == pytest.approx(1 - np.mean(classes == can))
    assert r["per_class"]["can"]["AP50"] == 0.0
    c = r["confusion"]
    row = c["counts"][c["classes"].index("can")]
    assert row[c["columns"].index("mug")] == sum(row) == int((classes == can).sum())
    lookalikes = np.isin(classes, [by_name(n).id for n in ("bottle", "can", "mug")])
    assert r["aims"]["n_bottle_can_mug"] == int(lookalikes.sum())
    assert r["aims"]["bottle_can_mug_confused"] == pytest.approx(
        (classes == can).sum() / lookalikes.sum()
    )

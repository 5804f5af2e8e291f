"""benchmarks/border_errors.py: which objects the image border cuts, and its table."""

import pickle
import sys

import numpy as np
import pytest
from benchmark_scripts import load_benchmark

from cass.errors import InputError
from cass.evaluation import save_result, synthetic_results
from cass.evaluation.io import validate_record


def load_script():
    return load_benchmark("border_errors")


def test_a_box_is_cut_when_it_touches_any_edge():
    script = load_script()
    boxes = np.array(
        [
            [10, 10, 50, 50],  # inside
            [0, 10, 50, 50],  # top row
            [10, 0, 50, 50],  # left column
            [10, 10, 480, 50],  # bottom row (exclusive end = height)
            [10, 10, 50, 640],  # right column
            [1, 1, 479, 639],  # one pixel from every edge
        ]
    )
    np.testing.assert_array_equal(
        script.cut_by_border(boxes, 640, 480), [False, True, True, True, True, False]
    )


def test_the_table_counts_every_object_once_per_group(tmp_path, monkeypatch, capsys):
    records = synthetic_results(6, seed=2)
    for i, r in enumerate(records):
        r["gt_bboxes"][0] = [0, 5, 40, 60]  # the first object of each frame is cut
        save_result(tmp_path / f"results_test_0_{i:04d}.pkl", r)
    monkeypatch.setattr(sys, "argv", ["border_errors.py", str(tmp_path)])
    load_script().main()
    lines = capsys.readouterr().out.splitlines()
    rows = {tuple(c.strip() for c in line.split("|")[1:3]): line for line in lines[2:]}
    n = lambda key: int(rows[key].split("|")[3])  # noqa: E731
    total = sum(len(r["gt_class_ids"]) for r in records)
    assert n(("all", "cut")) == len(records)
    assert n(("all", "inside")) == total - len(records)


def test_a_bad_record_of_a_list_pickle_is_named_with_its_index(tmp_path, monkeypatch):
    first, second = synthetic_results(2, seed=4)
    second["gt_bboxes"] = second["gt_bboxes"][:-1]  # one box short
    path = tmp_path / "results_test_0_0000.pkl"
    path.write_bytes(pickle.dumps([first, second]))
    monkeypatch.setattr(sys, "argv", ["border_errors.py", str(tmp_path)])
    with pytest.raises(InputError, match=r"results_test_0_0000\.pkl\[1\]: 'gt_bboxes' has"):
        load_script().main()


def _one_object(
    pred_rot_deg=0.0,
    pred_size=(0.3, 0.2, 0.25),
    pred_t=(0.0, 0.0, 0.8),
    scale=1.0,
    gt_scale=1.0,
    class_id=5,
    gt_size=(0.3, 0.2, 0.25),
):
    """A frame with one object (a laptop: not symmetric) and one prediction of it turned
    ``pred_rot_deg`` about y. Each sRT block carries its ``scale`` and its extents are
    divided by it (the same metric box)."""
    c, s_ = np.cos(np.radians(pred_rot_deg)), np.sin(np.radians(pred_rot_deg))
    gt, pred = np.eye(4), np.eye(4)
    gt[:3, :3] *= gt_scale
    gt[:3, 3] = (0.0, 0.0, 0.8)
    pred[:3, :3] = scale * np.array([[c, 0, s_], [0, 1, 0], [-s_, 0, c]])
    pred[:3, 3] = pred_t
    record = {
        "gt_class_ids": np.array([class_id]),
        "gt_RTs": gt[None],
        "gt_scales": np.array(gt_size)[None] / gt_scale,
        "gt_handle_visibility": np.array([1]),
        "pred_class_ids": np.array([class_id]),
        "pred_RTs": pred[None],
        "pred_scales": np.array(pred_size)[None] / scale,
        "pred_scores": np.array([0.9]),
    }
    return validate_record(record)


@pytest.mark.parametrize("scale, gt_scale", [(1.0, 1.0), (2.5, 1.0), (1.0, 0.4), (2.5, 0.4)])
def test_swapping_in_the_wrong_part_gives_a_perfect_box(scale, gt_scale):
    best = load_script().best_iou_with_true
    kw = dict(scale=scale, gt_scale=gt_scale)  # scale in the blocks is kept apart from R
    wrong_size = _one_object(pred_size=(0.2, 0.2, 0.25), **kw)
    assert best(wrong_size, 0) < 0.9
    assert best(wrong_size, 0, "size") == pytest.approx(1.0, abs=1e-9)
    assert best(wrong_size, 0, "rotation") == pytest.approx(best(wrong_size, 0), abs=1e-9)
    turned = _one_object(pred_rot_deg=40.0, **kw)
    assert best(turned, 0) < 0.9
    assert best(turned, 0, "rotation") == pytest.approx(1.0, abs=1e-9)
    assert best(turned, 0, "translation") == pytest.approx(best(turned, 0), abs=1e-9)
    both = _one_object(pred_rot_deg=40.0, pred_t=(0.03, 0.0, 0.82), **kw)
    assert best(both, 0, "rotation") < 0.9 and best(both, 0, "translation") < 0.9
    assert best(both, 0, "rotation+translation") == pytest.approx(1.0, abs=1e-9)
    # a bottle (symmetric about y) turned about y is already right
    # (36 degrees: a step of the rule's 20 turns; a square footprint, as a bottle has)
    round_box = dict(pred_rot_deg=36.0, pred_size=(0.1, 0.3, 0.1), gt_size=(0.1, 0.3, 0.1))
    bottle = _one_object(class_id=1, **round_box, **kw)
    assert best(bottle, 0) == pytest.approx(1.0, abs=1e-9)
    assert best(_one_object(class_id=5, **round_box, **kw), 0) < 0.9
    with pytest.raises(InputError, match="part='pose'"):
        best(both, 0, "pose")


def test_the_swap_table_is_printed(tmp_path, monkeypatch, capsys):
    for i, r in enumerate(synthetic_results(3, seed=5)):
        save_result(tmp_path / f"results_test_0_{i:04d}.pkl", r)
    monkeypatch.setattr(sys, "argv", ["border_errors.py", str(tmp_path), "--swap"])
    load_script().main()
    out = capsys.readouterr().out
    header = "| category | objects | n | as predicted | size | translation | rotation | "
    assert header + "rotation+translation |" in out
    rows = [line.split("|") for line in out.splitlines() if line.startswith("| all | inside |")]
    first, swap = rows  # the error table's row and the swap table's
    assert len(swap) == 10  # name, group, n, as predicted and the 4 swaps
    assert swap[4] == first[5]  # "as predicted" is the first table's IoU >= 0.5 share

"""benchmarks/border_errors.py: which objects the image border cuts, and its table."""

import importlib.util
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest

from cass.errors import InputError
from cass.evaluation import save_result, synthetic_results

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "border_errors.py"


def load_script():
    spec = importlib.util.spec_from_file_location("border_errors", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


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

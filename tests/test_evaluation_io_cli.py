"""Result-pickle validation (clear errors naming file and key) and `cass evaluate` end to end."""

from __future__ import annotations

import importlib.util
import json
import pickle
import subprocess
import sys
import types

import numpy as np
import pytest

from cass import cli
from cass.errors import InputError
from cass.evaluation import (
    NocsEvaluator,
    load_results,
    save_result,
    synthetic_results,
    validate_record,
    write_synthetic_results,
)


@pytest.fixture
def cass_main(monkeypatch):
    """``cass.cli.main``; a sibling subcommand module not written yet is replaced by a stub
    so that this file tests ``evaluate`` whatever the state of the other commands."""
    for name in cli.COMMANDS:
        module = f"cass.commands.{name}"
        if importlib.util.find_spec(module) is None:
            stub = types.ModuleType(module)
            stub.add_parser = lambda sub, _n=name: sub.add_parser(_n)
            monkeypatch.setitem(sys.modules, module, stub)
    return cli.main


@pytest.fixture
def record():
    return synthetic_results(1, seed=5)[0]


# -- validation -----------------------------------------------------------------------------


def test_valid_record_round_trips(record, tmp_path):
    path = save_result(tmp_path / "results_a.pkl", record)
    (frame,) = list(load_results(tmp_path))
    assert frame.source == str(path)
    np.testing.assert_array_equal(frame.gt_RTs, record["gt_RTs"])
    assert frame.pred_scores.dtype == np.float32  # kept for the reference's tie-breaking


def test_missing_key_names_it(record):
    del record["pred_RTs"]
    with pytest.raises(InputError, match=r"f\.pkl: missing key 'pred_RTs'"):
        validate_record(record, "f.pkl")


def test_wrong_shape_names_key_and_shapes(record):
    record["gt_RTs"] = record["gt_RTs"][:, :3, :]
    n = len(record["gt_class_ids"])
    with pytest.raises(InputError, match=rf"key 'gt_RTs': expected shape \({n}, 4, 4\).*got"):
        validate_record(record, "f.pkl")


def test_length_mismatch(record):
    record["pred_scores"] = record["pred_scores"][:-1]
    with pytest.raises(InputError, match="key 'pred_scores': expected shape"):
        validate_record(record, "f.pkl")


def test_non_finite_matrix(record):
    record["pred_RTs"] = record["pred_RTs"].copy()
    record["pred_RTs"][0, 1, 2] = np.nan
    with pytest.raises(
        InputError, match=r"key 'pred_RTs': non-finite value nan at index \(0, 1, 2\)"
    ):
        validate_record(record, "f.pkl")


def test_last_row_must_be_0001(record):
    record["gt_RTs"] = record["gt_RTs"].copy()
    record["gt_RTs"][0, 3, 2] = 0.1
    with pytest.raises(InputError, match=r"key 'gt_RTs'\[0\]: last row must be \(0, 0, 0, 1\)"):
        validate_record(record, "f.pkl")


@pytest.mark.parametrize("bad", [0, 7, -1])
def test_class_id_out_of_range(record, bad):
    record["pred_class_ids"] = record["pred_class_ids"].copy()
    record["pred_class_ids"][0] = bad
    with pytest.raises(
        InputError, match=rf"key 'pred_class_ids'\[0\]: class id {bad} out of range"
    ):
        validate_record(record, "f.pkl")


def test_negative_extent_and_bad_clouds(record):
    bad = dict(record, gt_scales=-record["gt_scales"])
    with pytest.raises(InputError, match="key 'gt_scales'.*>= 0"):
        validate_record(bad, "f.pkl")
    clouds = dict(record, gt_clouds=[np.zeros((5, 2))] * len(record["gt_class_ids"]))
    with pytest.raises(InputError, match=r"key 'gt_clouds'\[0\]: expected shape \(M, 3\)"):
        validate_record(clouds, "f.pkl")


def test_empty_predictions_and_missing_handle_visibility(record):
    record = dict(record, pred_class_ids=[], pred_RTs=[], pred_scales=[], pred_scores=[])
    del record["gt_handle_visibility"]
    frame = validate_record(record)
    assert frame.pred_RTs.shape == (0, 4, 4) and frame.gt_handle_visible.all()
    ev = NocsEvaluator()
    ev.process(record)
    assert ev.evaluate().metrics["mean"]["IoU25"] == 0.0


def test_empty_directory_and_unreadable_pickle(tmp_path):
    with pytest.raises(InputError, match="no results_\\*.pkl files"):
        list(load_results(tmp_path))
    (tmp_path / "results_x.pkl").write_bytes(b"not a pickle")
    with pytest.raises(InputError, match=r"results_x\.pkl: cannot read the pickle"):
        list(load_results(tmp_path))


def test_non_dict_pickle(tmp_path):
    (tmp_path / "results_y.pkl").write_bytes(pickle.dumps([1, 2]))
    with pytest.raises(InputError, match=r"results_y\.pkl\[0\]: expected a dict"):
        list(load_results(tmp_path))


# -- the command ----------------------------------------------------------------------------


def test_cli_end_to_end(cass_main, tmp_path, capsys):
    pred_dir = tmp_path / "preds"
    write_synthetic_results(pred_dir, 16, seed=9, with_clouds=True, cloud_points=48)
    out_dir, json_path = tmp_path / "report", tmp_path / "m.json"
    rc = cass_main(["evaluate", str(pred_dir), "--out", str(out_dir), "--json", str(json_path)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "| **mean** |" in printed and "IoU mode: legacy" in printed
    data = json.loads(json_path.read_text())
    assert data["iou_mode"] == "legacy" and data["frames"] == 16
    assert set(data["metrics"]) == {"bottle", "bowl", "camera", "can", "laptop", "mug", "mean"}
    keys = {"IoU25", "IoU50", "IoU75", "5deg2cm", "5deg5cm", "10deg2cm", "10deg5cm", "10deg10cm"}
    assert set(data["metrics"]["mean"]) == keys
    assert all(0.0 <= v <= 100.0 for v in data["metrics"]["mean"].values())
    assert data["reconstruction"]["mean"]["pairs"] > 0
    # the same numbers as the Python API
    ev = NocsEvaluator(emd_points=500)
    ev.process_many(load_results(pred_dir))
    api = ev.evaluate().to_dict()
    assert api["metrics"] == data["metrics"]
    assert json.loads((out_dir / "metrics.json").read_text())["metrics"] == data["metrics"]
    assert (out_dir / "report.md").read_text().startswith("# NOCS evaluation")
    png = (out_dir / "ap_curves.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_cli_exact_mode_and_cass_grid(cass_main, tmp_path, capsys):
    write_synthetic_results(tmp_path, 6, seed=1)
    json_path = tmp_path / "m.json"
    args = ["evaluate", str(tmp_path), "--iou-mode", "exact", "--shift-max", "15"]
    assert cass_main(args + ["--json", str(json_path), "--quiet"]) == 0
    assert capsys.readouterr().out == ""
    data = json.loads(json_path.read_text())
    assert data["iou_mode"] == "exact" and data["shift_max"] == 15.0
    assert data["curves"]["shift_thresholds"][-1] == 15.0


def test_cli_errors_are_one_line(cass_main, tmp_path, capsys):
    assert cass_main(["evaluate", str(tmp_path)]) == 2
    assert "no results_*.pkl files" in capsys.readouterr().err
    record = synthetic_results(1, seed=3)[0]
    record["gt_RTs"] = record["gt_RTs"].copy()
    record["gt_RTs"][0, 0, 0] = np.inf
    with open(tmp_path / "results_bad.pkl", "wb") as f:
        pickle.dump(record, f)
    assert cass_main(["evaluate", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "results_bad.pkl" in err and "'gt_RTs'" in err and "non-finite" in err
    assert "Traceback" not in err and err.count("\n") == 1
    assert cass_main(["evaluate", str(tmp_path / "nope")]) == 2
    assert "not a directory" in capsys.readouterr().err


def test_evaluation_does_not_import_torch():
    code = (
        "import sys, cass.evaluation, cass.commands.evaluate, cass.geometry.boxes; "
        "from cass.evaluation import synthetic_results, NocsEvaluator; "
        "ev = NocsEvaluator(); ev.process_many(synthetic_results(3)); ev.evaluate(); "
        "sys.exit('torch' in sys.modules)"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0

"""benchmarks/reproduce.py: one command per row, resumed where a checkpoint exists, a table.

The driver was run end to end (train, score under both pipelines, table) on
configs/tiny.yaml budgets; these tests keep its pieces honest without training.
"""

from benchmark_scripts import load_benchmark

from cass.training import load_config

reproduce = load_benchmark("reproduce")


def test_every_row_is_the_config_plus_its_override_and_resumes(tmp_path, capsys):
    assert set(reproduce.ROWS) == {
        "full",
        "full_seed1",
        "no_cass",
        "no_bm",
        "no_dm",
        "no_vae",
        "nocs",
    }
    config = str(reproduce.ROOT / "configs" / "table3.yaml")
    for row, (_, sets) in reproduce.ROWS.items():
        cfg = load_config(config, sets)  # each row's config is valid
        assert (cfg.seed == 1) == (row == "full_seed1")
        assert cfg.schedule.stage1 == 8000 and cfg.data.pose_batch == 8
    cmd = reproduce.train_command(config, "D", tmp_path / "no_bm", "no_bm", ["schedule.stage1=2"])
    assert cmd[2:5] == ["cass", "train", "--config"] and "--resume" not in cmd
    assert cmd[-4:] == ["--set", "model.no_bm=true", "--set", "schedule.stage1=2"]
    (tmp_path / "no_bm").mkdir()
    (tmp_path / "no_bm" / "checkpoint.pt").write_bytes(b"")
    assert "--resume" in reproduce.train_command(config, "D", tmp_path / "no_bm", "no_bm", [])
    assert reproduce.main(["--data", "D", "--runs", str(tmp_path), "--dry-run"]) == 0
    assert len(capsys.readouterr().out.strip().splitlines()) == len(reproduce.ROWS)


def test_table_has_every_metric_of_every_row_and_scoring():
    aps = {m: float(i) for i, m in enumerate(reproduce.METRICS)}
    scores = {p: {"metrics": aps, "CD": 0.5, "frames": 3} for p in reproduce.SCORINGS}
    text = reproduce.table({"full": scores, "nocs": {**scores}}, {"full": 7200.0})
    lines = text.strip().splitlines()
    assert len(lines) == 2 + 2 * 3 and "IoU50" in lines[0] and "10deg10cm" in lines[0]
    assert "| builtin segmenter, default |" in lines[4]  # the user's path beside GT masks
    assert lines[2].startswith("| CASS (full) | GT masks, paper protocol | 0.0 | 1.0")
    assert lines[2].endswith("| 2.00 |")


def test_training_time_is_read_from_the_runs_own_log(tmp_path):
    assert reproduce.train_seconds(tmp_path) == 0.0
    rows = [
        "stage,iteration,step,name,value",
        "1,50,50,loss,3.0",
        "1,50,50,sec_per_it,0.5",
        "1,100,100,sec_per_it,0.7",
        "1,100,100,sec_per_it,0.6",  # the same log redone after a resume: counted once
        "2,50,150,sec_per_it,2.0",
    ]
    (tmp_path / "scalars.csv").write_text("\n".join(rows) + "\n")
    assert reproduce.train_seconds(tmp_path) == 50 * 0.5 + 50 * 0.6 + 50 * 2.0

"""Train and score the paper's Table 3 and Table 1 rows on our data, resumably.

    python benchmarks/reproduce.py --data data/cass [--config configs/table3.yaml]
        [--runs runs/table3] [--only full,no_bm] [--set KEY=VALUE ...] [--split test]
        [--limit N] [--threads 1] [--device cpu] [--dry-run]

Each row is one `cass train` of the same config (the same schedule, data and seed) with one
override (:data:`ROWS`): the full model, the four ablations, the full model's second seed
and the NOCS-map baseline. A row whose ``model.pt`` exists is done; one with a
``checkpoint.pt`` is resumed (exactly); the others start. Each training runs in its own
process, its log in ``RUNS/<row>/train.log``; its training time is read from the run's own
``scalars.csv`` (:func:`train_seconds`), so a run stopped and resumed is counted whole.

Then every trained row is scored on ``--split`` (:data:`SCORINGS`): with ground-truth masks
under ``Pipeline.paper()`` (the network as the paper scores it) and ``Pipeline()`` (our
default steps after the network), and with the builtin segmenter under ``Pipeline()`` (what
a user gets), each in ``RUNS/<row>/score_<name>/`` (results pickles, resumable; redone when
the model changed), and ``RUNS/table.md`` / ``table.json`` get all eight NOCS APs and the
Chamfer distance of every row and scoring. ``--set`` overrides go
to every row (e.g. a smoke test with a few iterations).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: row name -> (its label in the tables, its overrides of the config)
ROWS: dict[str, tuple[str, list[str]]] = {
    "full": ("CASS (full)", []),
    "full_seed1": ("CASS (full), seed 1", ["seed=1"]),
    "no_cass": ("w/o CASS", ["model.no_cass=true"]),
    "no_bm": ("w/o BM", ["model.no_bm=true"]),
    "no_dm": ("w/o DM", ["model.no_dm=true"]),
    "no_vae": ("w/o VAE", ["model.no_vae=true"]),
    "nocs": ("NOCS map (baseline)", ["model.method=nocs"]),
}
METRICS = ("IoU25", "IoU50", "IoU75", "5deg2cm", "5deg5cm", "10deg2cm", "10deg5cm", "10deg10cm")
#: scoring name -> (its label in the tables, segmenter, pipeline: "paper" or "default")
SCORINGS: dict[str, tuple[str, str, str]] = {
    "paper": ("GT masks, paper protocol", "gt", "paper"),
    "default": ("GT masks, default", "gt", "default"),
    "builtin": ("builtin segmenter, default", "builtin", "default"),
}


def train_command(config: str, data: str, out: Path, row: str, extra: list[str]) -> list[str]:
    """The ``cass train`` command line of ``row`` (``--resume`` when a checkpoint exists)."""
    cmd = [sys.executable, "-m", "cass", "train", "--config", config, "--data", data]
    cmd += ["--out", str(out), "--quiet"]
    if (out / "checkpoint.pt").is_file():
        cmd.append("--resume")
    sets = ROWS[row][1] + list(extra)
    for s in sets:
        cmd += ["--set", s]
    return cmd


def train_row(config: str, data: str, out: Path, row: str, extra: list[str], threads: int) -> None:
    """Train (or resume) one row in its own process."""
    out.mkdir(parents=True, exist_ok=True)
    cmd = train_command(config, data, out, row, extra)
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "src"), env.get("PYTHONPATH")]))
    print(f"[{row}] {' '.join(cmd[2:])}", flush=True)
    with open(out / "train.log", "a") as log:
        done = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
    if done.returncode != 0:
        raise SystemExit(
            f"[{row}] training failed (exit {done.returncode}); see {out / 'train.log'}"
        )


def train_seconds(out: Path) -> float:
    """The seconds a run's iterations took, from its ``scalars.csv``: each logged
    ``sec_per_it`` times the iterations since the previous log of its stage (a log redone
    after a resume counts once; checkpointing and validation are not counted); 0 without
    the file."""
    path = out / "scalars.csv"
    if not path.is_file():
        return 0.0
    per_stage: dict[str, dict[int, float]] = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if row["name"] == "sec_per_it":
                per_stage.setdefault(row["stage"], {})[int(row["iteration"])] = float(row["value"])
    seconds = 0.0
    for logs in per_stage.values():
        before = 0
        for it in sorted(logs):
            seconds += (it - before) * logs[it]
            before = it
    return seconds


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def score_row(out: Path, data: str, split: str, limit: int | None, device: str) -> dict:
    """Score ``out/model.pt`` in each of :data:`SCORINGS`.

    Returns:
        ``{scoring: {"metrics": mean APs, "CD": mean CD (1e-3 m^2) or None, "frames"}}``.
    """
    from cass.evaluation.evaluator import evaluate
    from cass.evaluation.io import load_results
    from cass.inference.estimator import Estimator
    from cass.inference.pipeline import Pipeline
    from cass.inference.run_split import infer_split
    from cass.inference.segmenters import make_segmenter

    model = out / "model.pt"
    digest = _digest(model)
    estimator = Estimator.from_checkpoint(model, device=device, end_network=True)
    pipelines = {"paper": Pipeline.paper(), "default": Pipeline()}
    scores = {}
    for name, (_, segmenter_name, pipeline_name) in SCORINGS.items():
        segmenter = make_segmenter(segmenter_name, str(estimator.device))
        pipeline = pipelines[pipeline_name]
        folder = out / f"score_{name}"
        stamp = folder / "model.sha"
        stale = stamp.is_file() and stamp.read_text() != digest
        folder.mkdir(parents=True, exist_ok=True)
        infer_split(
            estimator,
            data,
            split,
            segmenter,
            folder,
            pipeline=pipeline,
            limit=limit,
            progress=False,
            restart=stale,
        )
        stamp.write_text(digest)
        report = evaluate(load_results(folder / "results"), class_ids=estimator.class_ids)
        report.write_json(folder / "metrics.json")
        recon = report.reconstruction_table()
        scores[name] = {
            "metrics": report.metrics["mean"],
            "CD": None if not recon else recon["mean"]["CD"],
            "frames": int(report.frames),
        }
    return scores


def table(rows: dict[str, dict], times: dict[str, float]) -> str:
    """The Markdown table of every scored row and scoring."""
    head = ["row", "masks, pipeline", *METRICS, "CD", "train h"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * 2 + "---:|" * (len(head) - 2)]
    for row, scores in rows.items():
        for name, (label, _, _) in SCORINGS.items():
            s = scores[name]
            aps = [f"{s['metrics'][m]:.1f}" for m in METRICS]
            cd = "" if s["CD"] is None else f"{s['CD']:.2f}"
            hours = f"{times.get(row, 0.0) / 3600:.2f}"
            lines.append("| " + " | ".join([ROWS[row][0], label, *aps, cd, hours]) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", required=True, help="dataset root (train, val and --split)")
    p.add_argument("--config", default=str(ROOT / "configs" / "table3.yaml"))
    p.add_argument("--runs", default="runs/table3", help="one folder per row, and the table")
    p.add_argument("--only", help="comma list of rows (default: all): " + ", ".join(ROWS))
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an override for every row (repeatable)",
    )
    p.add_argument("--split", default="test", help="the split scored (default test)")
    p.add_argument("--limit", type=int, help="score the first N frames only (smoke tests)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--device", default="cpu", help="scoring device (training: the config's)")
    p.add_argument("--no-train", action="store_true", help="score the rows already trained")
    p.add_argument("--dry-run", action="store_true", help="print the training commands only")
    args = p.parse_args(argv)

    names = list(ROWS) if not args.only else [n.strip() for n in args.only.split(",")]
    unknown = [n for n in names if n not in ROWS]
    if unknown:
        p.error(f"--only: unknown rows {unknown}; expected some of {list(ROWS)}")
    runs = Path(args.runs)
    if args.dry_run:
        for row in names:
            print(" ".join(train_command(args.config, args.data, runs / row, row, args.set)[2:]))
        return 0
    import torch

    torch.set_num_threads(args.threads)
    scored, times = {}, {}
    for row in names:
        out = runs / row
        if not args.no_train and not (out / "model.pt").is_file():
            train_row(args.config, args.data, out, row, args.set, args.threads)
        if not (out / "model.pt").is_file():
            print(f"[{row}] not trained; left out of the table", flush=True)
            continue
        times[row] = train_seconds(out)
        print(f"[{row}] scoring on {args.split}", flush=True)
        scored[row] = score_row(out, args.data, args.split, args.limit, args.device)
    runs.mkdir(parents=True, exist_ok=True)
    text = table(scored, times)
    (runs / "table.md").write_text(text)
    (runs / "table.json").write_text(json.dumps({"rows": scored, "train_seconds": times}, indent=1))
    print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

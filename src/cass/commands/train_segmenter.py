"""``cass train-segmenter``: train the built-in instance segmenter on a NOCS-format tree.

The run folder gets ``checkpoint.pt`` (resumable state), ``segmenter.pt`` (what
``BuiltinSegmenter.from_checkpoint`` loads), ``config.yaml``, ``scalars.csv``, ``loss.png``
and the scores on ``data.eval_split`` in ``segmenter_eval.json`` / ``.md``.
"""

from __future__ import annotations

from cass.commands._config_args import add_set_argument, apply_threads


def add_parser(sub) -> None:
    p = sub.add_parser(
        "train-segmenter", help="train the built-in instance segmenter", description=__doc__
    )
    p.add_argument("--config", default=None, help="YAML preset (configs/segmenter.yaml)")
    p.add_argument("--data", required=True, help="dataset root (cass generate output or NOCS)")
    p.add_argument("--out", required=True, help="run folder (checkpoints, logs, report)")
    p.add_argument("--iterations", type=int, default=None, help="schedule.iterations")
    p.add_argument("--resume", action="store_true", help="continue the run in --out exactly")
    add_set_argument(
        p, "--set optim.lr=1e-3 --set input.width=160 --set model.widths=[16,32,48,64,96]"
    )
    p.add_argument(
        "--evaluate-only",
        action="store_true",
        help="do not train: score --out/segmenter.pt on the eval split and write the report",
    )
    p.add_argument("--no-eval", action="store_true", help="skip scoring after training")
    p.add_argument("--eval-split", default=None, help="split to score (data.eval_split)")
    p.add_argument("--eval-limit", type=int, default=None, help="score the first N frames only")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args) -> int:
    import torch

    from cass.segmentation.config import load_segmenter_config
    from cass.segmentation.train import score_run, train_segmenter

    apply_threads(args.threads)
    overrides = [f"data.root={args.data}", *args.overrides]
    if args.iterations is not None:
        overrides.append(f"schedule.iterations={args.iterations}")
    if args.eval_split is not None:
        overrides.append(f"data.eval_split={args.eval_split}")
    if args.eval_limit is not None:
        overrides.append(f"data.eval_limit={args.eval_limit}")
    cfg = load_segmenter_config(args.config, overrides)
    if not args.evaluate_only:
        result = train_segmenter(cfg, args.out, resume=args.resume, progress=not args.quiet)
        losses = ", ".join(f"{k} {v:.4g}" for k, v in result["last"].items() if k != "lr")
        print(f"{args.out}: {result['iterations']} iterations; last losses: {losses}")
    if args.no_eval and not args.evaluate_only:
        return 0
    device = "cuda" if cfg.device == "auto" and torch.cuda.is_available() else cfg.device
    device = "cpu" if device == "auto" else device
    r = score_run(
        args.out,
        cfg.data.root,
        cfg.data.eval_split,
        cfg.data.eval_limit or None,
        device=device,
        progress=not args.quiet,
    )
    m = r["mean"]
    print(
        f"{args.out}: {cfg.data.eval_split} ({r['frames']} frames) "
        f"mask AP50 {100 * m['AP50']:.1f}, "
        f"AP75 {100 * m['AP75']:.1f}, precision {100 * m['precision']:.1f}, "
        f"recall {100 * m['recall']:.1f}; report in {args.out}/segmenter_eval.md"
    )
    return 0

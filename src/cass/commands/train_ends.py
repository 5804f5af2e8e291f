"""``cass train-ends``: train the end network that turns lying bottles, cans and mugs over.

The run folder gets ``checkpoint.pt`` (resumable state), ``ends.pt`` (what
``--end-network`` of predict and infer loads), ``config.yaml``, ``scalars.csv``,
``loss.png`` and ``ends_eval.json`` (right answers on the val split's instances).
"""

from __future__ import annotations

from cass.commands._config_args import add_set_argument, apply_threads


def add_parser(sub) -> None:
    p = sub.add_parser(
        "train-ends",
        help="train the end network for lying bottles, cans and mugs",
        description=__doc__,
    )
    p.add_argument("--config", default=None, help="YAML preset (configs/ends.yaml)")
    p.add_argument(
        "--data",
        required=True,
        nargs="+",
        metavar="DIR",
        help="dataset root (cass generate output or NOCS); several: trained on the union of "
        "their train splits, scored on their val splits",
    )
    p.add_argument("--out", required=True, help="run folder (checkpoints, logs, scores)")
    p.add_argument("--iterations", type=int, default=None, help="the config's iterations")
    p.add_argument("--resume", action="store_true", help="continue the run in --out exactly")
    add_set_argument(p, "--set lr=3e-4 --set rotation_noise_deg=10 --set workers=2")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args) -> int:
    from cass.ends.train import load_ends_config, train_ends

    apply_threads(args.threads)
    overrides = list(args.overrides)
    if args.iterations is not None:
        overrides.append(f"iterations={args.iterations}")
    cfg = load_ends_config(args.config, overrides)
    result = train_ends(cfg, args.data, args.out, resume=args.resume, progress=not args.quiet)
    scores = ", ".join(f"{k} {v:.3f}" for k, v in result["scores"].items() if "/" not in k)
    print(
        f"{args.out}: {result['iterations']} iterations, last loss {result['loss']:.4g}, "
        f"{result['sec_per_it'] * 1000:.0f} ms/it; right ends on {cfg.val_split}: {scores}"
    )
    return 0

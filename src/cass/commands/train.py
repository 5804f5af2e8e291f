"""``cass train``: the three-stage CASS training on a NOCS-format dataset.

Multi-GPU / multi-node: ``torchrun --nproc_per_node K -m cass train ...`` (PyTorch DDP).
"""

from __future__ import annotations

from cass.commands._config_args import add_set_argument


def add_parser(sub) -> None:
    p = sub.add_parser("train", help="train the CASS network (3 stages)", description=__doc__)
    p.add_argument(
        "--config", default=None, help="YAML preset (configs/tiny.yaml, cpu.yaml, paper.yaml)"
    )
    p.add_argument("--data", required=True, help="dataset root (cass generate output or NOCS)")
    p.add_argument("--out", required=True, help="run folder (checkpoints, logs, plots)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out exactly")
    p.add_argument(
        "--init",
        default=None,
        metavar="CKPT",
        help="start a new run from a checkpoint's weights (matching names and shapes; a "
        "layer given new trailing inputs is widened with zero weights for them), or "
        "'bundled' for the shipped model; e.g. with --set schedule.stage1=0",
    )
    p.add_argument(
        "--init-skip",
        action="append",
        default=[],
        metavar="MODULE",
        help="with --init: a module whose weights are not copied (repeatable), e.g. "
        "pose_head to retrain the head on other features",
    )
    add_set_argument(p, "--set optim.lr=3e-4 --set model.latent_dim=128 --set schedule.stage1=2000")
    p.add_argument("--no-val", action="store_true", help="skip validation on the val split")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from cass.training import build_model, load_config, train
    from cass.training.trainer import TrainingError, select_device
    from cass.training.validate import make_validator

    cfg = load_config(args.config, [f"data.root={args.data}", *args.overrides])
    init = args.init
    if init == "bundled":
        from cass.pretrained import model_path

        init = model_path()
    _, model_config = build_model(cfg)
    validate = None if args.no_val else make_validator(cfg, model_config, select_device(cfg.device))
    try:
        result = train(
            cfg,
            args.out,
            resume=args.resume,
            progress=not args.quiet,
            validate_fn=validate,
            init=init,
            init_skip=args.init_skip,
        )
    except TrainingError as exc:
        from cass.errors import InputError

        raise InputError(str(exc)) from None
    losses = ", ".join(f"{k} {v:.4g}" for k, v in result["last"].items())
    print(f"{args.out}: {result['step']} iterations; last losses: {losses}")
    return 0

"""Export the inference part of a training checkpoint (how the bundled model was made).

python -m cass.training.export runs/cpu/stage2.pt src/cass/pretrained/cass_cpu.pt
"""

from __future__ import annotations

import sys
from pathlib import Path

from cass.errors import InputError
from cass.training.checkpoint import load_checkpoint, save_checkpoint

__all__ = ["export_weights"]

# what inference needs; the optimiser, scheduler, RNG and loader states are left out
EXPORT_KEYS = ("model", "model_config", "categories", "config", "git_commit", "step", "stage")


def export_weights(src: str | Path, dst: str | Path) -> dict:
    """Write the weights, configs and provenance of checkpoint ``src`` to ``dst`` (atomic).

    Returns:
        The written payload (without the format tag).
    """
    ckpt = load_checkpoint(src)
    payload = {k: ckpt[k] for k in EXPORT_KEYS if k in ckpt}
    payload["source"] = {"file": Path(src).name, "init": ckpt.get("init")}
    save_checkpoint(dst, payload)
    return payload


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: python -m cass.training.export SRC_CHECKPOINT DST_WEIGHTS", file=sys.stderr)
        return 2
    try:
        out = export_weights(argv[0], argv[1])
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{argv[1]}: weights of {argv[0]} (step {out.get('step')})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

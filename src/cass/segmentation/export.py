"""The inference file ``segmenter.pt``: only what :class:`BuiltinSegmenter` needs.

A ``torch.save`` dict: ``format`` (:data:`FORMAT`), ``model`` (the network's state dict,
floating-point tensors in float16 to keep the file small), ``net`` / ``input`` / ``post``
(the configs as plain dicts), ``categories`` (names of class ids 1..C), ``score_threshold``,
``git_commit`` and ``iterations``. :func:`read_segmenter` also accepts a training
checkpoint of ``cass train-segmenter`` (its full-precision weights).
"""

from __future__ import annotations

from pathlib import Path

import torch

from cass.atomic import atomic_write
from cass.errors import InputError

__all__ = ["FORMAT", "TRAIN_KIND", "export_segmenter", "read_segmenter"]

FORMAT = "cass-segmenter-v1"
TRAIN_KIND = "segmenter"  # the ``kind`` of a training checkpoint of cass train-segmenter
_KEYS = ("model", "net", "input", "post", "categories")


def export_segmenter(path: str | Path, payload: dict, half: bool = True) -> None:
    """Write an inference file atomically.

    Args:
        path: destination.
        payload: the keys of the module doc except ``format``; ``model`` is a state dict.
        half: store floating-point tensors as float16.
    """
    state = {
        k: (v.detach().cpu().half() if half and v.is_floating_point() else v.detach().cpu())
        for k, v in payload["model"].items()
    }
    data = {"format": FORMAT, **payload, "model": state}
    atomic_write(path, lambda f: torch.save(data, f))


def read_segmenter(path: str | Path) -> dict:
    """Read an inference file (or a train-segmenter checkpoint) into the module doc's dict,
    weights in float32; a missing, damaged or foreign file raises InputError naming it."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"segmenter checkpoint {p}: file not found")
    try:
        data = torch.load(p, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises many types for a damaged file
        raise InputError(f"segmenter checkpoint {p}: not a readable torch file ({exc})") from None
    if isinstance(data, dict) and data.get("kind") == TRAIN_KIND and "export" in data:
        data = {"format": FORMAT, **data["export"], "model": data["model"]}
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise InputError(
            f"segmenter checkpoint {p}: not a cass segmenter (format {FORMAT!r} expected, "
            f"found {found!r}); make one with cass train-segmenter"
        )
    missing = [k for k in _KEYS if k not in data]
    if missing:
        raise InputError(f"segmenter checkpoint {p}: missing key(s) {missing}")
    data["model"] = {k: v.float() if v.is_floating_point() else v for k, v in data["model"].items()}
    return data

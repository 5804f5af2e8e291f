"""Export a network to ONNX with a record of the weights it came from.

Each network ``KIND`` becomes ``KIND.onnx`` and ``KIND.json`` in a folder. The record holds
the format tag, the SHA-256 of the network's weights (:func:`weights_sha256`, so a graph
is never run in place of other weights), the file it was loaded from, the SHA-256 of the
``.onnx`` file (so a damaged file is refused), its inputs and outputs, and the versions.
Both files are written atomically; the graph is checked against torch before it is kept.
"""

from __future__ import annotations

import hashlib
import io
import json
import warnings
from pathlib import Path

import numpy as np
import torch

from cass import __version__
from cass.atomic import atomic_write_bytes, atomic_write_text
from cass.errors import InputError
from cass.onnx.graphs import Graph

__all__ = ["FORMAT", "OPSET", "export_graph", "weights_sha256", "file_sha256", "read_record"]

FORMAT = "cass-onnx-v1"
OPSET = 17
CHECK_TOLERANCE = 1e-3  # onnxruntime against torch on the example inputs, absolute


def weights_sha256(module: torch.nn.Module) -> str:
    """SHA-256 of a module's state dict (names, dtypes, shapes and values)."""
    h = hashlib.sha256()
    for name, value in sorted(module.state_dict().items()):
        t = value.detach().cpu().contiguous()
        h.update(f"{name}:{t.dtype}:{tuple(t.shape)}".encode())
        h.update(t.numpy().tobytes() if t.dtype != torch.bfloat16 else t.float().numpy().tobytes())
    return h.hexdigest()


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _onnx_bytes(graph: Graph) -> bytes:
    buf = io.BytesIO()
    module = graph.module
    modes = [(m, m.training) for m in module.modules()]  # a wrapper's own flag is True
    module.eval()
    try:
        with warnings.catch_warnings():
            # the tracer's notes on Python-side shape checks, which it records as constants,
            # and the note that this exporter is the older one: the torch.export-based one
            # needs onnxscript and gave no faster graphs here
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.onnx.export(
                module,
                tuple(graph.inputs.values()),
                buf,
                dynamo=False,
                input_names=list(graph.inputs),
                output_names=list(graph.outputs),
                dynamic_axes=graph.dynamic,
                opset_version=OPSET,
            )
    finally:
        for m, mode in modes:
            m.training = mode
    return buf.getvalue()


def _check(graph: Graph, data: bytes) -> float:
    """The largest absolute difference between onnxruntime and torch on the example
    inputs; raises when it exceeds :data:`CHECK_TOLERANCE`."""
    from cass.onnx.runtime import make_session

    session = make_session(data)
    feeds = {k: v.numpy() for k, v in graph.inputs.items()}
    got = session.run(list(graph.outputs), feeds)
    with torch.no_grad():
        want = graph.module(*graph.inputs.values())
    want = want if isinstance(want, tuple) else (want,)
    worst = max(float(np.abs(w.numpy() - g).max()) for w, g in zip(want, got, strict=True))
    if not worst <= CHECK_TOLERANCE:
        raise InputError(
            f"ONNX export of the {graph.kind} network: onnxruntime differs from torch by "
            f"{worst:.2e} (more than {CHECK_TOLERANCE:g})"
        )
    return worst


def export_graph(graph: Graph, folder: str | Path, weights: str, **extra) -> dict:
    """Write ``folder/<kind>.onnx`` and ``folder/<kind>.json``.

    Args:
        graph: the network (:mod:`cass.onnx.graphs`).
        folder: created if missing.
        weights: :func:`weights_sha256` of the network the graph runs.
        extra: more JSON-ready entries for the record (``source``, ``votes``...).

    Returns:
        The record.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    data = _onnx_bytes(graph)
    worst = _check(graph, data)
    onnx_path = folder / f"{graph.kind}.onnx"
    atomic_write_bytes(onnx_path, data)
    record = {
        "format": FORMAT,
        "kind": graph.kind,
        "file": onnx_path.name,
        "onnx_sha256": hashlib.sha256(data).hexdigest(),
        "weights_sha256": weights,
        **extra,
        "inputs": list(graph.inputs),
        "outputs": list(graph.outputs),
        "opset": OPSET,
        "checked_max_abs_diff": worst,
        "torch": torch.__version__,
        "cass": __version__,
    }
    atomic_write_text(folder / f"{graph.kind}.json", json.dumps(record, indent=2) + "\n")
    return record


def read_record(folder: str | Path, kind: str) -> dict:
    """``folder/<kind>.json``, checked to be a cass ONNX record whose ``.onnx`` is intact.

    Raises:
        InputError: missing, unreadable or foreign record, or a damaged ``.onnx``.
    """
    path = Path(folder) / f"{kind}.json"
    try:
        record = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{path}: not found (write it with cass export --format onnx)") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable JSON record ({exc})") from None
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        got = record.get("format") if isinstance(record, dict) else type(record).__name__
        raise InputError(f"{path}: format {got!r}, expected {FORMAT!r}")
    onnx_path = Path(folder) / str(record.get("file", f"{kind}.onnx"))
    if not onnx_path.is_file():
        raise InputError(f"{onnx_path}: not found (named by {path})")
    if file_sha256(onnx_path) != record.get("onnx_sha256"):
        raise InputError(f"{onnx_path}: its SHA-256 is not the one {path} records (damaged?)")
    record["path"] = str(onnx_path)
    return record

"""Run an exported graph with onnxruntime, torch tensors in and out."""

from __future__ import annotations

import torch

from cass.errors import InputError

__all__ = ["PIP_HINT", "require_onnxruntime", "make_session", "OnnxGraph"]

PIP_HINT = "pip install 'cass[onnx]'"


def require_onnxruntime():
    """The ``onnxruntime`` module, or one line saying how to install it."""
    try:
        import onnxruntime
    except ImportError:
        raise InputError(
            f"the onnx backend needs onnxruntime, which is not installed: {PIP_HINT}"
        ) from None
    return onnxruntime


def _providers(ort, device: str) -> list[str]:
    """CUDA's execution provider first when asked for and present, then the CPU's."""
    if str(device).startswith("cuda") and "CUDAExecutionProvider" in ort.get_available_providers():
        return ["CUDAExecutionProvider", "CPUExecutionProvider"]
    return ["CPUExecutionProvider"]


def make_session(model, device: str = "cpu", threads: int | None = None):
    """An onnxruntime inference session of ``model`` (a path or the serialised bytes), with
    ``threads`` intra-op threads (default: torch's current thread count, which the
    commands' ``--threads`` sets)."""
    ort = require_onnxruntime()
    options = ort.SessionOptions()
    options.intra_op_num_threads = int(threads or torch.get_num_threads())
    options.inter_op_num_threads = 1
    options.log_severity_level = 3  # errors only: its notes on unused initialisers are noise
    return ort.InferenceSession(model, options, providers=_providers(ort, device))


class OnnxGraph:
    """An exported graph called like its torch module: positional tensors in, a tuple of
    CPU tensors out (its outputs, in the record's order).

    Args:
        record: the graph's record (:func:`cass.onnx.export.read_record`, with ``path``).
        device: ``"cuda..."`` runs it on CUDA's execution provider when onnxruntime has it.
    """

    def __init__(self, record: dict, device: str = "cpu"):
        self.record = record
        self.inputs = tuple(record["inputs"])
        self.outputs = tuple(record["outputs"])
        self.session = make_session(record["path"], device)

    def __call__(self, *tensors: torch.Tensor) -> tuple[torch.Tensor, ...]:
        feeds = {
            name: t.detach().cpu().numpy() for name, t in zip(self.inputs, tensors, strict=True)
        }
        return tuple(torch.from_numpy(a) for a in self.session.run(list(self.outputs), feeds))

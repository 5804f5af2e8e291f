"""ONNX export and the ``onnx`` backend (onnxruntime; ``pip install 'cass[onnx]'``).

    cass export --format onnx --out DIR        # every network the default pipeline runs
    cass predict ... --backend onnx [--onnx DIR]

:func:`export_onnx` writes the graphs with a record of the weights each came from;
:func:`use_onnx` makes an estimator and a segmenter run them (``Estimator.from_checkpoint(
backend="onnx")`` and ``BuiltinSegmenter.from_checkpoint(backend="onnx")`` call it).
"""

from cass.onnx.backend import BACKENDS, apply_backend, cache_root, export_onnx, use_onnx

__all__ = ["BACKENDS", "apply_backend", "cache_root", "export_onnx", "use_onnx"]

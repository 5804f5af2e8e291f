"""The built-in instance segmenter: a light RGB-D network trained on our generated data.

- :mod:`~cass.segmentation.model`: the encoder-decoder with semantic, centre and offset heads;
- :mod:`~cass.segmentation.inputs`: resizing and normalising a frame;
- :mod:`~cass.segmentation.targets`: training targets of a frame;
- :mod:`~cass.segmentation.cache`, :mod:`~cass.segmentation.data`: the downscaled training
  cache and batches;
- :mod:`~cass.segmentation.postprocess`: grouping pixels into instances;
- :mod:`~cass.segmentation.train`: ``cass train-segmenter``'s loop;
- :mod:`~cass.segmentation.metrics`, :mod:`~cass.segmentation.evaluate`: mask AP;
- :mod:`~cass.segmentation.segmenter`: :class:`BuiltinSegmenter`, what inference calls.

Names are imported lazily, so ``cass.segmentation.metrics`` works without torch.
"""

from __future__ import annotations

import importlib

__all__ = [
    "BuiltinSegmenter",
    "SegmenterConfig",
    "load_segmenter_config",
    "train_segmenter",
    "evaluate_segmenter",
    "MaskAPEvaluator",
]

_WHERE = {
    "BuiltinSegmenter": "segmenter",
    "SegmenterConfig": "config",
    "load_segmenter_config": "config",
    "train_segmenter": "train",
    "evaluate_segmenter": "evaluate",
    "MaskAPEvaluator": "metrics",
}


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(importlib.import_module(f"cass.segmentation.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'cass.segmentation' has no attribute {name!r}")

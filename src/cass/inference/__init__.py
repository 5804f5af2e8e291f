"""Inference: RGB-D image + intrinsics + masks -> pose, size and shape of every object.

    from cass.inference import Estimator, read_depth, read_rgb
    from cass.segmentation import BuiltinSegmenter
    est = Estimator.from_checkpoint()                 # the bundled cpu-preset model
    seg = BuiltinSegmenter.from_checkpoint(...)       # or cass.pretrained.segmenter_path()
    objects = est.predict(read_rgb(a), read_depth(b), "real", segmenter=seg)

Names are imported lazily, so ``cass.inference.records`` stays light.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "Estimator": "cass.inference.estimator",
    "Pipeline": "cass.inference.pipeline",
    "Detection": "cass.inference.records",
    "ObjectEstimate": "cass.inference.records",
    "read_rgb": "cass.inference.images",
    "read_depth": "cass.inference.images",
    "make_segmenter": "cass.inference.segmenters",
    "refine_pose": "cass.inference.icp",
    "draw_overlay": "cass.inference.outputs",
    "nocs_result": "cass.inference.outputs",
    "write_scene_ply": "cass.inference.outputs",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'cass.inference' has no attribute {name!r}")

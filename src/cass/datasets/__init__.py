"""NOCS-format data: synthetic scene generation, the on-disk encodings, writer and reader.

Typical use::

    from cass.datasets import GenerateConfig, NocsDataset, generate

    generate(GenerateConfig(out="data/cass", split="test", frames=100), workers=2)
    for frame in NocsDataset("data/cass", "test"):        # or the NOCS root, "real_test"
        frame.color, frame.depth, frame.mask, frame.RTs, frame.sizes
"""

from cass.datasets.generate import GenerateConfig, generate
from cass.datasets.reader import NocsDataset
from cass.datasets.record import FrameRecord
from cass.datasets.scene import SceneConfig
from cass.datasets.writer import frame_paths, write_frame, write_model

__all__ = [
    "FrameRecord",
    "GenerateConfig",
    "NocsDataset",
    "SceneConfig",
    "frame_paths",
    "generate",
    "write_frame",
    "write_model",
]

# Torch datasets and batch mixing for training, imported on first use so that the data
# engine above (and the evaluator that reads its files) never needs torch.
_LAZY = {
    "AugmentConfig": "cass.datasets.augment",
    "InputSpec": "cass.datasets.item",
    "InstanceDataset": "cass.datasets.instances",
    "InstanceWindow": "cass.datasets.window",
    "build_instance_cache": "cass.datasets.instance_cache",
    "collate_instances": "cass.datasets.instances",
    "ShapeCloudDataset": "cass.datasets.shape_set",
    "MixedBatchLoader": "cass.datasets.mixing",
    "MixedBatchSampler": "cass.datasets.mixing",
    "collate_mixed": "cass.datasets.mixing",
}
__all__ += list(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'cass.datasets' has no attribute {name!r}")

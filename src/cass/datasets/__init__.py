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

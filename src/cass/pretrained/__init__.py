"""The bundled model, segmenter and end network, shipped inside the package.

``cass_cpu.pt`` is the ``cpu`` preset with the dense pose head (``pose_head: dense``,
``no_dm``, ``geo_pool: max``, ``flip_canonical``, ``dense_pixels``, a mean+max-pooled RGB-D
encoder, lying instances oversampled, mask and crop augmentation; its checkpoint carries
that config) trained on our generated data, ``segmenter.pt`` the builtin segmenter and
``ends.pt`` the end network (:mod:`cass.ends`); docs/results.md gives the commands that
made them and the metrics they reach.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from cass.errors import InputError

__all__ = ["model_path", "segmenter_path", "ends_path"]

MODEL = "cass_cpu.pt"
SEGMENTER = "segmenter.pt"
ENDS = "ends.pt"


def _bundled(name: str) -> Path:
    path = Path(str(resources.files(__name__) / name))
    if not path.is_file():
        raise InputError(
            f"bundled file {path} is missing (a damaged install?); pass --checkpoint explicitly"
        )
    return path


def model_path() -> Path:
    """Path of the bundled CASS checkpoint."""
    return _bundled(MODEL)


def segmenter_path() -> Path:
    """Path of the bundled builtin-segmenter checkpoint."""
    return _bundled(SEGMENTER)


def ends_path() -> Path:
    """Path of the bundled end network (:mod:`cass.ends`)."""
    return _bundled(ENDS)

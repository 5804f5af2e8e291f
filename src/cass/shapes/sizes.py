"""Realistic metric sizes per category (metres), shared by generators, importer and tests.

``LONGEST`` is the range of the longest box extent of real instances; the importer draws
a plausible size from it when a user mesh comes without a metric scale (ShapeNet models
are normalised to a unit diagonal). ``CHECKS`` lists, per category, the axis the
generators are specified on and its range (the issue's numbers).
"""

from __future__ import annotations

import numpy as np

__all__ = ["LONGEST", "CHECKS", "plausible_longest"]

LONGEST: dict[str, tuple[float, float]] = {
    "bottle": (0.15, 0.33),
    "bowl": (0.12, 0.25),
    "camera": (0.09, 0.16),
    "can": (0.06, 0.17),
    "laptop": (0.28, 0.40),
    "mug": (0.10, 0.16),
    "distractor": (0.05, 0.25),
}

# category -> list of (axis index or "xz" for the larger horizontal extent, low, high)
CHECKS: dict[str, list[tuple[int | str, float, float]]] = {
    "bottle": [(1, 0.15, 0.33)],
    "bowl": [("xz", 0.12, 0.25)],
    "camera": [(0, 0.09, 0.16)],
    "can": [(1, 0.06, 0.17)],
    "laptop": [(0, 0.28, 0.40)],
    "mug": [(1, 0.07, 0.13), (0, 0.10, 0.16)],
}


def plausible_longest(category: str, rng: np.random.Generator) -> float:
    """Draw a longest extent (metres) typical of ``category`` (distractor range if unknown)."""
    lo, hi = LONGEST.get(category, LONGEST["distractor"])
    return float(rng.uniform(lo, hi))

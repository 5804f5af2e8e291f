"""Geometry in numpy: rotations, similarity transforms, the pinhole camera, alignment, boxes."""

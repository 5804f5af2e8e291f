"""Tracking over RGB-D video: :class:`Tracker` follows the objects that the estimator finds,
aligning each one's reconstruction to the depth of every new frame."""

from cass.tracking.tracker import TrackedObject, Tracker, TrackerConfig

__all__ = ["Tracker", "TrackerConfig", "TrackedObject"]

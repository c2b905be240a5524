"""Geometry helpers."""

from .segments import SegmentDistances, capsule_distances, segment_distances

__all__ = ["SegmentDistances", "capsule_distances", "segment_distances"]

"""Geometry helpers."""

from .compiled import compiled_closest
from .segments import SegmentDistances, capsule_distances, segment_distances

__all__ = ["SegmentDistances", "capsule_distances", "compiled_closest", "segment_distances"]

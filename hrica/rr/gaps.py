"""A histogram of the time between robot states (or between ticks of the robot's clock).

Both sides of the Robot Raconteur seam count their gaps in the same bins: the service
between consecutive ticks of its clock, the client between consecutive *new* states
(``seqno`` advanced). A normal gap is one robot period (2 ms at 500 Hz); anything in the
bins from 20 ms up is a stall worth finding (see :mod:`hrica._realtime` for the causes).
"""

from __future__ import annotations

import bisect
import math
from typing import Any

__all__ = ["GAP_EDGES_MS", "GapHistogram"]

GAP_EDGES_MS = (0.0, 3.0, 5.0, 10.0, 20.0, 50.0, 100.0, 250.0, 500.0, math.inf)
"""Bin edges [ms]: bin i counts gaps in [edge_i, edge_i+1)."""


class GapHistogram:
    """Counts of gaps [s] in the bins of :data:`GAP_EDGES_MS`, plus the longest one.

    ``add`` costs ≈ 0.3 µs (a bisection over 10 edges), cheap enough for every tick.
    """

    def __init__(self) -> None:
        self._edges_s = [e * 1e-3 for e in GAP_EDGES_MS[:-1]]
        self.counts = [0] * (len(GAP_EDGES_MS) - 1)
        self.longest_s = 0.0
        """The longest gap added [s]."""

    def add(self, gap_s: float) -> None:
        """Count one gap [s]."""
        self.counts[max(bisect.bisect_right(self._edges_s, gap_s) - 1, 0)] += 1
        if gap_s > self.longest_s:
            self.longest_s = gap_s

    @property
    def count(self) -> int:
        """Gaps counted."""
        return sum(self.counts)

    def at_least(self, ms: float) -> int:
        """Gaps in the bins starting at or above ``ms`` [ms] (``ms`` must be a bin edge)."""
        return sum(c for e, c in zip(GAP_EDGES_MS, self.counts, strict=False) if e >= ms)

    def as_dict(self) -> dict[str, Any]:
        """``{"edges_ms", "counts", "longest_ms"}`` (JSON-ready; the last edge is ``null``)."""
        edges = [None if math.isinf(e) else e for e in GAP_EDGES_MS]
        return {"edges_ms": edges, "counts": list(self.counts), "longest_ms": 1e3 * self.longest_s}

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> GapHistogram:
        """The histogram of :meth:`as_dict`."""
        h = cls()
        h.counts = [int(c) for c in doc["counts"]]
        h.longest_s = float(doc["longest_ms"]) * 1e-3
        return h

    def format(self) -> str:
        """One line, e.g. ``"<3 ms 4912 · 3–5 ms 80 · … · longest 4.2 ms"`` (no empty bins)."""
        parts = []
        for k, c in enumerate(self.counts):
            if not c:
                continue
            lo, hi = GAP_EDGES_MS[k], GAP_EDGES_MS[k + 1]
            if lo == 0:
                label = f"<{hi:g} ms"
            else:
                label = f"≥{lo:g} ms" if math.isinf(hi) else f"{lo:g}–{hi:g} ms"
            parts.append(f"{label} {c}")
        parts.append(f"longest {1e3 * self.longest_s:.1f} ms")
        return " · ".join(parts)

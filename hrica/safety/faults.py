"""Injected faults of a soak scenario: what goes wrong, when, and how it is applied.

Kinds (each active on an interval [t0, t1) of simulated time):

* ``stale`` — no frame arrives (the sensor or the perception process stalls);
* ``frozen`` — every frame repeats the last image bit for bit (a stuck driver);
* ``invalid`` — 30 % of the pixels of every frame are NaN (a burst of invalid pixels);
* ``phantom`` — a frame shows a 5 cm sphere inside the arm (at the middle of a link);
* ``coal`` — one obstacle of every frame carries a geometry Coal cannot query, so Coal
  raises inside the control cycle;
* ``encoder`` — the joint measurement is NaN (Pinocchio is never fed it: the state update
  raises, the cycle stops);
* ``overrun`` — every cycle takes 3 ms more than it does (a busy CPU).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["FAULT_KINDS", "Fault", "FaultPlan"]

FAULT_KINDS = ("stale", "frozen", "invalid", "phantom", "coal", "encoder", "overrun")
#: Injected extra cycle time of an ``overrun`` fault [s].
OVERRUN_EXTRA_S = 3e-3
#: Fraction of pixels set to NaN by an ``invalid`` fault.
INVALID_FRACTION = 0.3


class Fault(NamedTuple):
    """One injected fault: ``kind`` active for t0 ≤ t < t1 [s]."""

    kind: str
    t0: float
    t1: float


class FaultPlan:
    """The faults of one scenario; :meth:`active` asks whether a kind is on at time t."""

    def __init__(self, faults: list[Fault] | tuple[Fault, ...] = ()) -> None:
        self.faults = tuple(faults)

    @classmethod
    def random(
        cls,
        rng: np.random.Generator,
        duration: float,
        probability: float = 0.5,
        max_faults: int = 2,
    ) -> FaultPlan:
        """Up to ``max_faults`` random faults, each with ``probability``, 0.05–0.4 s long."""
        faults = []
        for _ in range(max_faults):
            if rng.uniform() < probability:
                kind = str(rng.choice(FAULT_KINDS))
                length = float(rng.uniform(0.05, 0.4)) if kind != "encoder" else 0.004
                t0 = float(rng.uniform(0.2, max(duration - length, 0.3)))
                faults.append(Fault(kind, t0, t0 + length))
        return cls(faults)

    def active(self, kind: str, t: float) -> bool:
        """True if a fault of ``kind`` is on at time ``t``."""
        return any(f.kind == kind and f.t0 <= t < f.t1 for f in self.faults)

    @property
    def kinds(self) -> list[str]:
        """The kinds in the plan."""
        return [f.kind for f in self.faults]

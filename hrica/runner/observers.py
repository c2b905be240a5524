"""Observers of :func:`hrica.runner.run`: what watches a run without steering it.

An observer is any callable taking a :class:`CycleInfo` at the end of every cycle (after u
is computed, before it is sent); it may also have ``finish(result)``, called once with the
:class:`~hrica.runner.RunResult` (the viewer's ``close`` stays the caller's). Observers with
``needs_people = False`` let the runner skip computing the people's capsules per cycle.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import numpy as np

from .._progress import Progress
from ..control.avoidance import AvoidanceStep
from ..references.sample import ReferenceSample
from ..state import RobotState

__all__ = ["CycleInfo", "Observer", "ProgressObserver", "SafetyLogObserver"]


class CycleInfo(NamedTuple):
    """What an observer (a viewer, a recorder) sees at the end of each cycle.

    Attributes:
        k: Cycle index. t: Time [s]. state: Robot state at θ(t).
        reference: The reference sample at t. step: The controller's output.
        perception: The newest perception result, or ``None`` if none arrived this cycle.
        humans: Ground-truth human capsules at t (empty without a human).
        human_poses: The operators' poses at t (:class:`~hrica.scene.HumanPose`), for meshes.
        u: The command sent [rad/s], shape (n,). safe: The safety layer's
            :class:`~hrica.safety.SafeStep` (None without one). overrun: The cycle counted as
            an overrun. obstacles: Number of obstacles in use. compute_time_s: Measured
            controller time [s] (reported, never used in a decision of a simulated run).
    """

    k: int
    t: float
    state: RobotState
    reference: ReferenceSample
    step: AvoidanceStep
    perception: Any
    humans: list[Any]
    human_poses: list[Any] = []  # noqa: RUF012 (NamedTuple default, never mutated)
    u: Any = None
    safe: Any = None
    overrun: bool = False
    obstacles: int = 0
    compute_time_s: float = 0.0


class Observer(Protocol):
    """``observer(info)`` every cycle; optional ``finish(result)`` and ``needs_people``."""

    def __call__(self, info: CycleInfo) -> None: ...


class ProgressObserver:
    """A progress bar over the run's cycles (updated every 250 cycles)."""

    needs_people = False

    def __init__(self, cycles: int, label: str, enabled: bool | None = None) -> None:
        self.bar = Progress(cycles, label, enabled=enabled).__enter__()

    def __call__(self, info: CycleInfo) -> None:
        if info.k % 250 == 0:
            self.bar.update(info.k)

    def finish(self, result: Any) -> None:
        self.bar.__exit__(None, None, None)


class SafetyLogObserver:
    """The per-cycle :class:`~hrica.safety.SafetyLog`, saved to ``path`` (None: counted only).

    Without a safety layer every cycle is recorded as nominal (the command as computed).
    """

    needs_people = False

    def __init__(self, nq: int, links: list[str], path: str | Path | None = None) -> None:
        from ..safety.log import SafetyLog

        self.log = SafetyLog(nq, links)
        self.path = path
        self.layer: Any = None

    def __call__(self, info: CycleInfo) -> None:
        safe = info.safe
        if safe is None:
            from ..safety.layer import CycleMode, SafeStep

            s = info.step
            n = info.state.n
            safe = SafeStep(s.u, s.u, s, None, None, CycleMode.NOMINAL, np.zeros(n, bool))
            self.log.record(info.t, info.state.q, safe, obstacles=info.obstacles,
                            cycle_time=info.compute_time_s)  # fmt: skip
            return
        self.log.record(info.t, info.state.q, safe, obstacles=info.obstacles,
                        cycle_time=info.compute_time_s, overrun=info.overrun, u=info.u)  # fmt: skip

    def finish(self, result: Any) -> None:
        if result.layer is not None:
            self.log.incidents = list(result.layer.incidents)
        if self.path is not None:
            self.log.save(self.path)
        result.metrics["safety_log_records"] = self.log.count


def as_observers(observers: Any) -> list[Callable[[CycleInfo], None]]:
    """None, one callable or an iterable of them → a list."""
    if observers is None:
        return []
    if callable(observers):
        return [observers]
    return list(observers)

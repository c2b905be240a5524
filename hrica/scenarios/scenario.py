"""What a closed-loop run simulates: robot, start, task, people, fixtures, cameras, time."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import InvalidParameterError
from ..robots.robot import Robot
from ..safety.faults import FaultPlan
from .timing import Timing

__all__ = ["Scenario"]


def _default_fixtures() -> tuple[Any, ...]:
    from ..scene import paper_environment

    return tuple(paper_environment())


@dataclass(frozen=True, eq=False)
class Scenario(Timing):
    """One closed-loop situation, independent of how it is sensed, controlled or driven;
    its time (``duration_s`` default 10 s, ``seed``, rates, latency) is a :class:`Timing`.

    Attributes:
        robot: The robot model (:func:`hrica.load_robot`).
        reference: The task: anything with ``sample(t) -> ReferenceSample``
            (:class:`~hrica.references.ConstantPose`, :class:`~hrica.references.WaypointPath`).
        start: θ(0) [rad], shape (n,) (default ``robot.q_home``).
        people: The operators' motions (:class:`~hrica.scene.HumanMotion`), base frame.
        fixtures: Static scene primitives a depth camera sees (default: the paper's room).
        cameras: Depth cameras (:class:`~hrica.perception.DepthCamera`); the synthetic Kinect
            sensing uses the first (default: the Kinect v1 in its default pose).
        faults: Injected faults (simulated time; :class:`~hrica.safety.faults.FaultPlan`).
        name: A label (JSON ``scenario``).
    """

    robot: Robot
    reference: Any
    start: NDArray[np.float64] | None = None
    people: tuple[Any, ...] = ()
    fixtures: tuple[Any, ...] = field(default_factory=_default_fixtures)
    cameras: tuple[Any, ...] = ()
    faults: FaultPlan = field(default_factory=FaultPlan)
    name: str = ""

    def __post_init__(self) -> None:
        if not hasattr(self.reference, "sample"):
            raise InvalidParameterError(
                "reference must have sample(t) (ConstantPose, WaypointPath), got "
                f"{self.reference!r}"
            )
        self.check_timing()
        if self.start is not None:
            q = np.asarray(self.start, dtype=float)
            if q.shape != (self.robot.nq,) or not np.isfinite(q).all():
                raise InvalidParameterError(
                    f"start must be a finite ({self.robot.nq},) configuration of "
                    f"{self.robot.name}, got shape {q.shape}"
                )
        object.__setattr__(self, "people", tuple(self.people))
        object.__setattr__(self, "fixtures", tuple(self.fixtures))
        object.__setattr__(self, "cameras", tuple(self.cameras))

    @property
    def q0(self) -> NDArray[np.float64]:
        """θ(0) [rad], shape (n,)."""
        q = self.robot.q_home if self.start is None else self.start
        return np.array(q, dtype=float)

    @property
    def cycles(self) -> int:
        """Number of control cycles, round(duration / dt)."""
        return round(self.duration_s / self.dt)

    @property
    def leave_time(self) -> float:
        """When the last person has left [s] (the end of the last keyframe; nan: never)."""
        ends = [float(getattr(p, "duration", np.nan)) for p in self.people]
        return max(ends) if ends else float("nan")

    def camera(self) -> Any:
        """The first camera (default: a Kinect v1 at 320 × 240 in its default pose)."""
        if self.cameras:
            return self.cameras[0]
        from ..perception import DepthCamera

        return DepthCamera.kinect_v1("320x240")

    def with_(self, **changes: Any) -> Scenario:
        """A copy with ``changes`` (``dataclasses.replace``)."""
        return replace(self, **changes)

    @classmethod
    def from_toml(cls, path: Any) -> Scenario:
        """Read a scenario file (format: :mod:`hrica.scenarios.toml`)."""
        from .toml import load_scenario

        return load_scenario(path)

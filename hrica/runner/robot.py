r"""Robot strategies of :func:`hrica.runner.run`: who owns the clock and integrates u.

A :class:`RobotDriver` runs the cycles and calls back the runner's :class:`Loop`:
``u = loop.command(k, t, θ)`` with the cycle index k, the time t [s] and the robot's θ(t)
[rad], shape (n,); it sends u and then calls ``loop.sent(k, t, violation)`` (False from it
stops the run). ``realtime`` says whose clock t is:

* :class:`SimulatedDriver` (``realtime = False``) — t = k·dt of simulated time, θ integrated
  by :class:`~hrica.sim.SimulatedRobot` (eq 1, θ̇ = u, hard stops at the joint limits; a
  non-finite command is replaced by zero). Nothing in it reads the wall clock, so a run gives
  the same numbers on any machine.
* the Robot Raconteur driver (:class:`hrica.experiments.remote.RemoteDriver`,
  ``realtime = True``) — t is the loop's wall-clock time on absolute 1/f deadlines; the
  remote robot integrates u itself.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from ..scenarios.scenario import Scenario
from ..sim import SimulatedRobot

__all__ = ["Loop", "RobotDriver", "SimulatedDriver"]


class Loop(Protocol):
    """The runner's side of a cycle, called by a :class:`RobotDriver`."""

    def command(self, k: int, t: float, q: NDArray[np.float64]) -> NDArray[np.float64]: ...

    def sent(self, k: int, t: float, violation: bool = False) -> bool: ...


class RobotDriver(Protocol):
    """A robot strategy: ``drive`` runs the scenario's cycles; returns extra JSON metrics."""

    realtime: bool

    def drive(self, scenario: Scenario, loop: Loop) -> dict[str, float | int]: ...


class SimulatedDriver:
    """The simulated robot on simulated time (see the module docstring)."""

    realtime = False

    def drive(self, scenario: Scenario, loop: Loop) -> dict[str, float | int]:
        robot = scenario.robot
        dt = scenario.dt
        sim = SimulatedRobot(robot, scenario.q0, dt)
        for k in range(scenario.cycles):
            t = k * dt
            u = loop.command(k, t, sim.q)
            before = sim.hard_stops
            sim.step(u if np.isfinite(u).all() else np.zeros_like(u))
            q = sim.q
            violation = bool(
                sim.hard_stops > before or np.any(q < robot.lower) or np.any(q > robot.upper)
            )
            if loop.sent(k, t, violation) is False:
                break
        return {}

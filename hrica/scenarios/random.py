r"""Random scenarios of the soak: a person walking up and away, a small task, faults.

Scenario ``index`` of a soak with base seed S draws from ``default_rng([S, index])``, in this
order (so that any split of a soak over processes gives the same scenarios):

* **Walk** — a :class:`~hrica.scene.KeyframedWalk`: start ``start_distance`` from the base in
  front of the robot (|bearing| < 60°), walk at a random speed (``human_speed``) to a point
  ``stop_distance`` from the base (|bearing| < 45°), stand 0.3–1 s, walk back out (paths
  redrawn until they keep ``path_clearance`` from the task point, if that is > 0).
* **Task** — a constant pose within ±5 cm of the tool at ``q_home``, or a small rectangle
  (5–20 cm sides, in the yz or xz plane, 0.8–1.5 s per side) around a point near it.
* **Faults** — :meth:`~hrica.safety.faults.FaultPlan.random`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from ..references import ConstantPose, WaypointPath, rectangle_waypoints
from ..robots.robot import Robot
from ..safety.faults import FaultPlan
from ..state import RobotState
from .scenario import Scenario

__all__ = ["SoakDraw", "segment_clearance", "soak_scenario"]


class SoakDraw(NamedTuple):
    """A soak scenario and what was drawn for it.

    Attributes:
        scenario: The scenario. speed: Walking speed [m/s]. kinect: Rendered sensing.
    """

    scenario: Scenario
    speed: float
    kinect: bool


def segment_clearance(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> float:
    """Distance [m] of point p from the segment a–b (any dimension)."""
    ab = b - a
    s = float(np.clip((p - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(a + s * ab - p))


def draw_walk(rng: np.random.Generator, cfg: Any, task_xy: np.ndarray | None = None):
    """The person's walk and speed [m/s] (see the module docstring)."""
    from ..scene import KeyframedWalk

    def point(r_range, bearing):
        r, th = rng.uniform(*r_range), rng.uniform(-bearing, bearing)
        return r * np.array([np.cos(th), np.sin(th)])

    for _ in range(1000):  # same draws in the same order; path_clearance 0 takes the first
        start = point(cfg.start_distance, np.pi / 3)
        stop = point(cfg.stop_distance, np.pi / 4)
        speed = float(rng.uniform(*cfg.human_speed))
        t1 = float(np.linalg.norm(stop - start)) / speed
        t2 = t1 + rng.uniform(0.3, 1.0)
        out = point(cfg.start_distance, np.pi / 3)
        if task_xy is None or cfg.path_clearance <= 0:
            break
        gap = min(segment_clearance(start, stop, task_xy), segment_clearance(stop, out, task_xy))
        if gap >= cfg.path_clearance:
            break
    t3 = t2 + float(np.linalg.norm(out - stop)) / speed
    return KeyframedWalk([(0.0, *start), (t1, *stop), (t2, *stop), (t3, *out)]), speed


def draw_task(rng: np.random.Generator, p0: np.ndarray) -> Any:
    """A constant pose or a small rectangle near ``p0`` (see the module docstring)."""
    if rng.uniform() < 0.5:
        return ConstantPose(p0 + rng.uniform(-0.05, 0.05, 3))
    centre = p0 + rng.uniform(-0.05, 0.05, 3)
    corners = rectangle_waypoints(
        centre, rng.uniform(0.05, 0.2), rng.uniform(0.05, 0.2), str(rng.choice(["yz", "xz"]))
    )
    return WaypointPath(corners, float(rng.uniform(0.8, 1.5)), start=p0)


def soak_scenario(robot: Robot, cfg: Any, index: int) -> SoakDraw:
    """Scenario ``index`` of the soak ``cfg`` (:class:`~hrica.safety.soak.SoakConfig`)."""
    rng = np.random.default_rng([cfg.seed, index])
    p0 = RobotState(robot, robot.q_home).ee_position
    motion, speed = draw_walk(rng, cfg, p0[:2])
    reference = draw_task(rng, p0)
    plan = FaultPlan.random(rng, cfg.duration_s, cfg.fault_probability)
    kinect = cfg.kinect_every > 0 and index % cfg.kinect_every == cfg.kinect_every - 1
    scenario = Scenario(
        robot,
        reference,
        people=(motion,),
        faults=plan,
        name=f"soak {cfg.seed}/{index}",
        **cfg.timing(seed=cfg.seed * 100003 + index),
    )
    return SoakDraw(scenario, speed, kinect)

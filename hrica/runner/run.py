r"""The one closed loop: a :class:`~hrica.scenarios.Scenario` run with strategies and observers.

Per control cycle k (t from the robot strategy: k·dt of simulated time, or the real loop's):

1. θ(t) from the robot (an ``encoder`` fault makes the *measurement* NaN; the truth stays).
2. Sensing: the frames that became available at t. Per frame the ``phantom`` / ``coal``
   faults are applied to its obstacles; the watchdog of the safety layer (if any) judges it
   (stamp, frozen digest, invalid pixels, intrusion η ≤ 0) and only an accepted frame
   replaces the obstacles in use.
3. Control: u = controller(θ, reference(t), obstacles) — the paper's controller directly, or
   through the :class:`~hrica.safety.SafetyLayer`. Its overrun decision uses the cycle time
   of the *robot's* clock: in simulation 0 plus an injected ``overrun`` fault's 3 ms (so the
   same seed gives the same run on any machine); against a real robot the measured time.
   The measured controller time is logged beside (``compute_time_ms_*``).
4. Observers see the cycle (:class:`~hrica.runner.CycleInfo`); the robot integrates u.

After the run: the ground truth (:func:`~hrica.runner.ground_truth.human_distances`) and the
metrics (:func:`~hrica.runner.metrics.run_metrics`).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from ..control.avoidance import AvoidanceController, AvoidanceStep
from ..obstacles import Obstacle
from ..safety.faults import OVERRUN_EXTRA_S
from ..scenarios.scenario import Scenario
from ..state import RobotState
from .ground_truth import human_distances
from .metrics import RunLog, compute_times, run_metrics, trim
from .observers import CycleInfo, as_observers
from .robot import RobotDriver, SimulatedDriver
from .sensing import Frame

__all__ = ["RunResult", "run"]


@dataclass
class RunResult:
    """A finished run.

    Attributes:
        scenario: What was run. metrics: The JSON ``metrics`` block. log: Per-cycle records.
        layer: The safety layer (its counts and incidents), or None.
        ssm_scale_min: Smallest SSM speed scale of any cycle (1: never slowed).
    """

    scenario: Scenario
    metrics: dict[str, float | int]
    log: RunLog
    layer: Any = None
    ssm_scale_min: float = 1.0

    def to_json_dict(self, **settings: Any) -> dict[str, Any]:
        """``scenario``, ``robot``, ``duration_s``, ``control_rate_hz``, ``seed``, ``people``,
        the ``settings`` given (sensing, avoidance, …) and ``metrics`` (inf/NaN → null)."""
        s = self.scenario
        rate = s.control_rate_hz
        doc: dict[str, Any] = {
            "scenario": s.name,
            "robot": s.robot.name,
            "duration_s": s.duration_s,
            "control_rate_hz": int(rate) if float(rate).is_integer() else rate,
            "seed": s.seed,
            "people": len(s.people),
            **settings,
        }
        doc["metrics"] = {k: json_number(v) for k, v in self.metrics.items()}
        return doc


def json_number(v: float | int) -> float | int | None:
    """JSON has no inf/NaN: a distance that never came in range is reported as null."""
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v


def _phantom(state: RobotState) -> Obstacle:
    """A ``phantom`` fault: a 5 cm sphere in the middle of the arm (possibly human)."""
    caps = [c for c in state.capsules() if c.joint > 0]
    c = caps[len(caps) // 2]
    sphere = coal.Sphere(0.05)
    return Obstacle.from_shape(
        sphere, pin.SE3(np.eye(3), (c.a + c.b) / 2), label="phantom", human=True
    )


def _corrupt(obs: Obstacle) -> Obstacle:
    """A ``coal`` fault: the same obstacle with a geometry Coal cannot query (``coal.distance``
    raises a Boost.Python ``ArgumentError``; the constructor refuses such a geometry, so the
    copy is corrupted after construction, as memory corruption or a bad plug-in would)."""
    bad = copy.copy(obs)
    bad.geometry = object()  # type: ignore[assignment]
    bad.label = f"corrupt {obs.label}"
    return bad


class _Loop:
    """The runner's side of every cycle (see the module docstring)."""

    def __init__(self, scenario, controller, sensing, layer, observers, avoidance, realtime):
        robot = scenario.robot
        self.scenario, self.controller, self.sensing = scenario, controller, sensing
        self.layer, self.observers, self.avoidance = layer, observers, avoidance
        self.realtime = realtime
        self.faults = scenario.faults
        self.reference = scenario.reference
        self.state = RobotState(robot, scenario.q0)
        self.truth = RobotState(robot, scenario.q0)
        links = [li.name for li in controller.field.calculator(self.state).links]
        capacity = scenario.cycles + (16 if realtime else 0)
        self.log = RunLog.allocate(capacity, robot.nq, links)
        self.obstacles: list[Obstacle] = []
        self.deferred: list[tuple[int, list[Obstacle]]] = []
        self.count = 0
        self.last: AvoidanceStep | None = None
        self.scale_min = 1.0
        self.ssm_scale_min = 1.0
        self.watchdog = layer.watchdog if layer is not None else None
        self.calc = None
        if self.watchdog is not None:
            from ..avoidance.link_distances import LinkDistanceCalculator

            self.calc = LinkDistanceCalculator(robot, controller.field.eta_lim)
        self.people = scenario.people
        self.show_people = bool(self.people) and any(
            getattr(o, "needs_people", True) for o in observers
        )

    def _take(self, frame: Frame) -> None:
        obs = list(frame.obstacles)
        if self.faults.active("phantom", frame.stamp):
            obs.append(_phantom(self.truth))
        if self.faults.active("coal", frame.stamp) and obs:
            obs[0] = _corrupt(obs[0])
        if self.watchdog is not None:
            intrusion = False
            if obs:
                try:
                    intrusion = bool(self.calc.compute(self.truth, obs).contact.any())
                except Exception:  # a corrupt obstacle: the controller cycle will report it
                    intrusion = False
            verdict = self.watchdog.observe(
                frame.stamp, digest=frame.digest, n_pixels=frame.n_pixels,
                n_invalid=frame.n_invalid, n_blank=frame.n_blank,
                n_out_of_range=frame.n_out_of_range, intrusion=intrusion,
            )  # fmt: skip
            if not verdict.accepted:
                return
        self.obstacles = obs

    def command(self, k: int, t: float, q: np.ndarray) -> np.ndarray:
        state, log = self.state, self.log
        q_meas = np.full_like(q, np.nan) if self.faults.active("encoder", t) else q
        perception = None
        if self.sensing is not None:
            frames = self.sensing.poll(t, q)
            if frames:
                self.truth.update(q)
                for f in frames:
                    self._take(f)
                    perception = f.result
        obstacles = self.obstacles
        ref = self.reference.sample(t)
        layer, safe, overrun = self.layer, None, False
        t0 = time.perf_counter()
        if layer is not None:
            safe = layer.step(state, ref, obstacles if self.avoidance else (), t, q=q_meas)
            measured = time.perf_counter() - t0
            spent = measured if self.realtime else 0.0  # simulated compute takes no time
            if self.faults.active("overrun", t):
                spent += OVERRUN_EXTRA_S
            overrun = spent > layer.overrun_budget
            u = layer.finish_cycle(spent)
            self.scale_min = min(self.scale_min, safe.scale)
            if safe.ssm is not None:
                self.ssm_scale_min = min(self.ssm_scale_min, safe.ssm.scale)
            step = safe.step
            if step is None:  # the controller failed this cycle: report the last good terms
                step = self.last._replace(u=u) if self.last is not None else self._kinematic(u, ref)
        else:
            state.update(q_meas)
            if self.avoidance:
                step = self.controller.step(state, ref, obstacles)
            else:  # the paper's runs without avoidance: distances are still measured
                step = self.controller.step(state, ref)
            measured = time.perf_counter() - t0
            u = step.u
        self.last = step
        log.cycle_time[k] = measured
        if step is not None:
            if step.field is not None:
                log.link_distance[k] = step.field.distances.nearest_in_range()
            elif obstacles:
                if self.realtime:  # kept out of the real-time loop
                    self.deferred.append((k, obstacles))
                else:
                    d = self.controller.field.calculator(state).compute(state, obstacles)
                    log.link_distance[k] = d.nearest_in_range()
            if step.repulsion is not None:
                log.f_r_norm[k] = float(np.linalg.norm(step.repulsion.f_r))
            res = step.control
            log.e_p[k] = res.e_p
            log.p[k] = ref.p_d - res.e_p
            log.e_qv_norm[k] = res.orientation_error_norm
        else:
            log.e_p[k] = log.p[k] = np.nan
            log.e_qv_norm[k] = np.nan
        log.t[k] = t
        log.q[k] = q
        log.u[k] = u
        log.p_d[k] = ref.p_d
        if self.observers:
            humans: list[Any] = []
            poses: list[Any] = []
            if self.show_people:
                humans = [c for p in self.people for c in p.capsules(t)]
                poses = [p.pose(t) for p in self.people]
            info = CycleInfo(k, t, state, ref, step, perception, humans, poses, u, safe,
                             overrun, len(obstacles), measured)  # fmt: skip
            for o in self.observers:
                o(info)
        return u

    def _kinematic(self, u: np.ndarray, ref: Any) -> AvoidanceStep | None:
        try:
            return AvoidanceStep(
                u, self.layer.controller.kinematic.step(self.state, ref), None, None
            )
        except Exception:  # no state to report from: the cycle's terms stay NaN
            return None

    def sent(self, k: int, t: float, violation: bool = False) -> bool:
        self.log.joint_limit_violation[k] = violation
        self.count = k + 1
        idle = getattr(self.sensing, "idle", None)
        if idle is not None:
            idle(t)
        return self.count < len(self.log.t)


def run(
    scenario: Scenario,
    *,
    controller: AvoidanceController | None = None,
    sensing: Any = None,
    safety: Any = None,
    observers: Any = (),
    robot: RobotDriver | None = None,
    avoidance: bool = True,
) -> RunResult:
    """Run ``scenario`` closed loop; return its metrics and log.

    Args:
        scenario: Robot, start, task, people, fixtures, cameras, duration, seed, faults.
        controller: The controller (default ``AvoidanceController(robot, dt=scenario.dt)``);
            with ``safety`` it is ``safety.controller``.
        sensing: A :class:`~hrica.runner.Sensing` strategy (None: no obstacles; e.g.
            :class:`~hrica.runner.CapsuleSensing`, :class:`~hrica.runner.KinectSensing`).
        safety: A :class:`~hrica.safety.SafetyLayer` around the controller, or None (the
            paper's controller alone).
        observers: Callables taking a :class:`~hrica.runner.CycleInfo` every cycle (viewer,
            recorder, :class:`~hrica.runner.SafetyLogObserver`,
            :class:`~hrica.runner.ProgressObserver`); ``finish(result)`` is called at the end.
        robot: The robot strategy (default :class:`~hrica.runner.SimulatedDriver`).
        avoidance: Pass the obstacles to the controller (False: the paper's runs without
            avoidance; the distances are still measured and reported).

    Returns:
        :class:`RunResult`; ``metrics`` holds :func:`~hrica.runner.metrics.run_metrics`, the
        measured ``compute_time_ms_median``/``p99`` and, with a safety layer, the
        ``safety_*`` counts.
    """
    if safety is not None:
        controller = safety.controller
    elif controller is None:
        controller = AvoidanceController(scenario.robot, dt=scenario.dt)
    driver = SimulatedDriver() if robot is None else robot
    observers = as_observers(observers)
    loop = _Loop(scenario, controller, sensing, safety, observers, avoidance, driver.realtime)
    try:
        extra = driver.drive(scenario, loop)
    finally:
        close = getattr(sensing, "close", None)
        if close is not None:
            close()
    if loop.count == 0:
        from ..exceptions import HricaError

        raise HricaError(f"the run of {scenario.name or 'the scenario'} completed no cycle")
    log = trim(loop.log, loop.count) if loop.count < len(loop.log.t) else loop.log
    if loop.deferred:
        state = RobotState(scenario.robot)
        calc = controller.field.calculator(state)
        for k, obstacles in loop.deferred:
            if k < loop.count:
                state.update(log.q[k])
                log.link_distance[k] = calc.compute(state, obstacles).nearest_in_range()
    log.human_distance[:] = human_distances(scenario.robot, scenario.people, log.t, log.q)
    sensed = getattr(sensing, "metrics", None)
    metrics = run_metrics(
        log,
        scenario.robot,
        dt=scenario.dt,
        people=bool(scenario.people),
        leave_time=scenario.leave_time,
        realtime=driver.realtime,
        extra=extra,
        sensing=sensed() if sensed is not None else None,
        eta_lim=controller.field.eta_lim,
    )
    wd = loop.watchdog
    if safety is not None:
        metrics.update(
            safety_watchdog_stops=safety.stops,
            safety_overruns=safety.overruns,
            safety_incidents=len(safety.incidents),
            safety_ssm_scale_min=loop.scale_min,
            safety_frames_rejected=sum(wd.rejected.values()) if wd is not None else 0,
        )
    result = RunResult(scenario, metrics, log, safety, loop.ssm_scale_min)
    for o in observers:
        finish = getattr(o, "finish", None)
        if finish is not None:
            finish(result)
    metrics.update(compute_times(log))
    return result

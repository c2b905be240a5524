r"""Soak runs: many randomised human approaches, closed loop, with the safety layer and faults.

Each scenario (seeded by ``(seed, index)``):

* **Human** — a :class:`~hrica.scene.KeyframedWalk` in the spirit of
  :class:`~hrica.scene.RandomApproach` but shorter: start 1.8–2.2 m from the base in front
  of the robot (|bearing| < 60°), walk at a random speed (``human_speed`` range) to a point
  ``stop_distance`` from the base (|bearing| < 45°), stand 0.3–1 s, walk back out.
* **Arm task** — a constant pose within ±5 cm of p0, or a small rectangle (5–20 cm sides, in
  the yz or xz plane, 0.8–1.5 s per side) around a point near p0.
* **Faults** — :meth:`FaultPlan.random` (up to two of :data:`~hrica.safety.faults.FAULT_KINDS`).
* **Sensing** — by default (for speed) the obstacles are the person's ground-truth body
  capsules (``Obstacle.from_shape(coal.Capsule)``), sampled at the sensor rate and delivered
  after the perception latency — the timing of the real pipeline without rendering. Every
  ``kinect_every``-th scenario instead renders each frame with the synthetic Kinect (noise on)
  and runs the full perception pipeline (exact body filter, clustering, octrees).
* **Checks per cycle** — the command is finite and within the velocity limits, θ stays within
  its limits (the simulated robot's hard stops are counted as violations), and the ground-truth
  capsule distance between robot and person (``≤ 0``: a collision).
"""

from __future__ import annotations

import copy
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import coal
import numpy as np
import pinocchio as pin

from .._progress import Progress
from ..avoidance.link_distances import LinkDistanceCalculator
from ..control.avoidance import AvoidanceController
from ..exceptions import InvalidParameterError
from ..geometry import capsule_distances
from ..obstacles import Obstacle
from ..references import ConstantPose, WaypointPath, rectangle_waypoints
from ..robots.registry import load_robot
from ..robots.robot import Robot
from ..sim import SimulatedRobot
from ..state import RobotState
from .deceleration import CommandRamp
from .faults import INVALID_FRACTION, OVERRUN_EXTRA_S, FaultPlan
from .layer import SafetyLayer
from .log import SafetyLog
from .ssm import SpeedSeparationMonitor, SSMParameters
from .watchdog import PerceptionWatchdog

__all__ = [
    "MUST_BE_ZERO",
    "ScenarioResult",
    "SoakConfig",
    "capsule_obstacle",
    "run_scenario",
    "run_soak",
    "summarise",
]

SAFETY_MODES = ("ssm", "watchdog", "off")
#: The JSON counts that must be zero.
MUST_BE_ZERO = (
    "collisions",
    "nonfinite_commands",
    "velocity_limit_violations",
    "joint_limit_violations",
)


@dataclass(frozen=True)
class SoakConfig:
    """Parameters of a soak run (see the module docstring).

    Attributes:
        scenarios: Number of scenarios N.
        seed: Base seed S.
        duration_s: Simulated time per scenario [s].
        control_rate_hz, sensor_rate_hz, perception_latency_s: Loop timing.
        human_speed: Range of walking speeds [m/s].
        start_distance, stop_distance: Ranges of the start and stop distance from the base [m].
        kinect_every: Every k-th scenario uses the synthetic Kinect + perception (0: none).
        fault_probability: Chance of each of up to two faults per scenario.
        safety: ``"ssm"`` (watchdog + SSM + ramp), ``"watchdog"`` (no SSM) or ``"off"``
            (the paper's controller alone; faults still injected).
        ssm: The SSM terms.
        watchdog_max_age_s: Watchdog max age [s].
        log_dir: Write each scenario's safety log there (``None``: keep only the counts).
        path_clearance: Smallest horizontal distance [m] of the person's straight walking
            paths from the task point p0 (0: any path, the person may walk through the arm).
    """

    scenarios: int = 200
    seed: int = 0
    duration_s: float = 2.5
    control_rate_hz: float = 500.0
    sensor_rate_hz: float = 30.0
    perception_latency_s: float = 1.0 / 30.0
    human_speed: tuple[float, float] = (0.5, 1.6)
    start_distance: tuple[float, float] = (1.8, 2.2)
    stop_distance: tuple[float, float] = (1.3, 1.8)
    kinect_every: int = 10
    fault_probability: float = 0.5
    safety: str = "ssm"
    ssm: SSMParameters = field(default_factory=SSMParameters)
    watchdog_max_age_s: float = 0.1
    log_dir: str | None = None
    path_clearance: float = 0.0

    def __post_init__(self) -> None:
        if int(self.scenarios) < 1:
            raise InvalidParameterError(f"scenarios must be ≥ 1, got {self.scenarios!r}")
        if self.safety not in SAFETY_MODES:
            raise InvalidParameterError(
                f"safety must be one of {SAFETY_MODES}, got {self.safety!r}"
            )
        for name in ("human_speed", "start_distance", "stop_distance"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise InvalidParameterError(f"{name} must be a range 0 < lo ≤ hi, got {(lo, hi)}")
        if self.stop_distance[1] > self.start_distance[0]:
            raise InvalidParameterError("stop_distance must lie inside start_distance")
        if not self.duration_s > 0 or not self.control_rate_hz > 0 or not self.sensor_rate_hz > 0:
            raise InvalidParameterError("duration_s, control_rate_hz, sensor_rate_hz must be > 0")


class ScenarioResult(NamedTuple):
    """Counts of one scenario (the soak JSON sums them)."""

    index: int
    kinect: bool
    faults: list[str]
    human_speed: float
    cycles: int
    collisions: int
    min_distance_m: float
    nonfinite_commands: int
    velocity_limit_violations: int
    joint_limit_violations: int
    watchdog_stops: int
    overruns: int
    log_records: int
    incidents: int
    min_ssm_scale: float


def capsule_obstacle(
    a: np.ndarray, b: np.ndarray, radius: float, velocity: np.ndarray | None = None, label=""
) -> Obstacle:
    """A person's body capsule a–b of ``radius`` as a known obstacle (Coal's capsule axis is
    local z), declared human (the SSM applies v_h, C and Z_d to it)."""
    axis = b - a
    length = float(np.linalg.norm(axis))
    z = axis / length if length > 1e-9 else np.array([0.0, 0.0, 1.0])
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    R = np.column_stack((x, np.cross(z, x), z))
    M = pin.SE3(R, (a + b) / 2)
    return Obstacle.from_shape(
        coal.Capsule(radius, length), M, velocity=velocity, label=label, human=True
    )


def _segment_clearance(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> float:
    ab = b - a
    s = float(np.clip((p - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(a + s * ab - p))


def _walk(rng: np.random.Generator, cfg: SoakConfig, task_xy: np.ndarray | None = None):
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
        gap = min(_segment_clearance(start, stop, task_xy), _segment_clearance(stop, out, task_xy))
        if gap >= cfg.path_clearance:
            break
    t3 = t2 + float(np.linalg.norm(out - stop)) / speed
    return KeyframedWalk([(0.0, *start), (t1, *stop), (t2, *stop), (t3, *out)]), speed


def _task(rng: np.random.Generator, p0: np.ndarray):
    if rng.uniform() < 0.5:
        return ConstantPose(p0 + rng.uniform(-0.05, 0.05, 3))
    centre = p0 + rng.uniform(-0.05, 0.05, 3)
    corners = rectangle_waypoints(
        centre, rng.uniform(0.05, 0.2), rng.uniform(0.05, 0.2), str(rng.choice(["yz", "xz"]))
    )
    return WaypointPath(corners, float(rng.uniform(0.8, 1.5)), start=p0)


class _Frame(NamedTuple):
    stamp: float
    obstacles: list[Obstacle]
    digest_source: np.ndarray | None
    n_pixels: int
    n_invalid: int
    n_blank: int


class _CapsuleSensing:
    """Ground-truth human capsules as obstacles at the sensor rate (no rendering)."""

    def __init__(self, motion, robot_caps_fn, eta_lim: float) -> None:
        self.motion = motion
        self.robot_caps = robot_caps_fn
        self.keep = eta_lim + 0.15  # prefilter: both move < 0.15 m in a frame + latency
        self._last_digest: np.ndarray | None = None
        self._noise = np.random.default_rng(0)

    def capture(self, t: float, q: np.ndarray, plan: FaultPlan, segments=None) -> _Frame:
        ha, hb = self.motion.model.segments(self.motion.pose(t)) if segments is None else segments
        hr = self.motion.model.radii
        ra, rb, rr = self.robot_caps()
        d = capsule_distances(ra[:, None], rb[:, None], rr[:, None], ha[None], hb[None], hr[None])
        near = np.flatnonzero(d.min(axis=0) < self.keep)
        v = self.motion.centre_velocity(t)
        obstacles = [capsule_obstacle(ha[k], hb[k], float(hr[k]), v, f"human {k}") for k in near]
        # a real image is never bit-identical to the previous one (sensor noise): emulate it
        digest = np.concatenate((ha.ravel(), hb.ravel(), self._noise.normal(size=4)))
        if plan.active("frozen", t) and self._last_digest is not None:
            digest = self._last_digest  # the stuck driver repeats the last data
        self._last_digest = digest
        n = 320 * 240
        n_invalid = int(INVALID_FRACTION * n) if plan.active("invalid", t) else 0
        return _Frame(t, obstacles, digest, n, n_invalid, 0)


class _KinectSensing:
    """The synthetic Kinect (noise on) and the full perception pipeline."""

    def __init__(self, robot: Robot, motion, seed: int) -> None:
        from ..perception import DepthCamera
        from ..perception.joint_history import JointHistory
        from ..perception.pipeline import Perception
        from ..scene import KinectNoise, Scene, SyntheticKinect

        self.scene = Scene.paper(robot, [motion])
        camera = DepthCamera.kinect_v1("320x240")
        self.kinect = SyntheticKinect(camera, KinectNoise(), seed=seed)
        self.perception = Perception(robot, camera, method="exact")
        self.history = JointHistory(robot.nq, capacity=512)
        self.rng = np.random.default_rng(seed + 1)
        self._last: np.ndarray | None = None

    def capture(self, t: float, q: np.ndarray, plan: FaultPlan, segments=None) -> _Frame:
        depth = self.kinect.render(self.scene, t, q).depth
        if plan.active("frozen", t) and self._last is not None:
            depth = self._last
        elif plan.active("invalid", t):
            depth = depth.copy()
            depth[self.rng.uniform(size=depth.shape) < INVALID_FRACTION] = np.nan
        self._last = depth
        res = self.perception.process(depth, t, self.history)
        return _Frame(
            t, list(res.obstacles), depth, depth.size, res.n_invalid, res.n_no_measurement
        )


def _phantom(state: RobotState) -> Obstacle:
    caps = [c for c in state.capsules() if c.joint > 0]
    c = caps[len(caps) // 2]
    centre = (c.a + c.b) / 2
    # a spurious detection stands for a sensed cluster: possibly human
    sphere = coal.Sphere(0.05)
    return Obstacle.from_shape(sphere, pin.SE3(np.eye(3), centre), label="phantom", human=True)


def _corrupt(obs: Obstacle) -> Obstacle:
    """The same obstacle with a geometry Coal cannot query: ``coal.distance`` raises a
    Boost.Python ``ArgumentError`` on it (the constructor refuses such a geometry, so the
    copy is corrupted after construction, as memory corruption or a bad plug-in would)."""
    bad = copy.copy(obs)
    bad.geometry = object()  # type: ignore[assignment]
    bad.label = f"corrupt {obs.label}"
    return bad


def run_scenario(robot: Robot, cfg: SoakConfig, index: int) -> ScenarioResult:
    """Simulate scenario ``index`` of ``cfg`` closed loop; return its counts."""
    rng = np.random.default_rng([cfg.seed, index])
    dt = 1.0 / cfg.control_rate_hz
    cycles = round(cfg.duration_s / dt)
    sim = SimulatedRobot(robot, robot.q_home, dt)
    state = RobotState(robot, sim.q)
    motion, speed = _walk(rng, cfg, state.ee_position[:2])
    reference = _task(rng, state.ee_position)
    plan = FaultPlan.random(rng, cfg.duration_s, cfg.fault_probability)
    kinect = cfg.kinect_every > 0 and index % cfg.kinect_every == cfg.kinect_every - 1
    controller = AvoidanceController(robot, dt=dt)
    ssm = SpeedSeparationMonitor(robot, cfg.ssm) if cfg.safety == "ssm" else None
    watchdog = (
        PerceptionWatchdog(cfg.watchdog_max_age_s, detect_frozen=True)
        if cfg.safety != "off"
        else None
    )
    # "off": the paper's controller alone (no watchdog, SSM or ramp); fallbacks still catch
    ramp = CommandRamp(np.full(robot.nv, np.inf), dt) if cfg.safety == "off" else None
    layer = SafetyLayer(controller, ssm=ssm, watchdog=watchdog, ramp=ramp)
    calc = LinkDistanceCalculator(robot, controller.field.eta_lim)
    links = [li.name for li in calc.links]
    log = SafetyLog(robot.nq, links)

    def robot_caps():
        caps = state.capsules()
        return (
            np.array([c.a for c in caps]),
            np.array([c.b for c in caps]),
            np.array([c.radius for c in caps]),
        )

    if kinect:
        sensing: Any = _KinectSensing(robot, motion, seed=cfg.seed * 100003 + index)
    else:
        sensing = _CapsuleSensing(motion, robot_caps, controller.field.eta_lim)
    period, latency = 1.0 / cfg.sensor_rate_hz, cfg.perception_latency_s
    next_capture, pending = 0.0, []
    obstacles: list[Obstacle] = []
    vmax = robot.velocity_limit
    counts = dict(collisions=0, nonfinite=0, vel=0, jl=0)
    d_min, s_min = np.inf, 1.0
    for k in range(cycles):
        t = k * dt
        q_meas = sim.q
        if plan.active("encoder", t):
            q_meas = np.full_like(q_meas, np.nan)
        if kinect:
            sensing.history.append(t, sim.q)
        human = motion.model.segments(motion.pose(t))
        if t + 1e-12 >= next_capture:
            next_capture += period
            if not plan.active("stale", t):
                pending.append((t + latency, sensing.capture(t, sim.q, plan, human)))
        while pending and pending[0][0] <= t + 1e-12:
            frame = pending.pop(0)[1]
            obs = list(frame.obstacles)
            if plan.active("phantom", frame.stamp):
                obs.append(_phantom(state))
            if plan.active("coal", frame.stamp) and obs:
                obs[0] = _corrupt(obs[0])
            intrusion = False
            if watchdog is not None and obs:
                try:
                    intrusion = bool(calc.compute(state, obs).contact.any())
                except Exception:  # a corrupt obstacle: the controller cycle will report it
                    intrusion = False
            verdict = (
                watchdog.observe(
                    frame.stamp,
                    depth=frame.digest_source,
                    n_pixels=frame.n_pixels,
                    n_invalid=frame.n_invalid,
                    n_blank=frame.n_blank,
                    intrusion=intrusion,
                )
                if watchdog is not None
                else None
            )
            if verdict is None or verdict.accepted:
                obstacles = obs
        t0 = time.perf_counter()
        safe = layer.step(state, reference.sample(t), obstacles, t, q=q_meas)
        elapsed = time.perf_counter() - t0
        if plan.active("overrun", t):
            elapsed += OVERRUN_EXTRA_S
        overrun = elapsed > layer.overrun_budget
        u = layer.finish_cycle(elapsed)
        log.record(
            t, state.q, safe, obstacles=len(obstacles), cycle_time=elapsed, overrun=overrun, u=u
        )
        if not np.isfinite(u).all():
            counts["nonfinite"] += 1
        elif np.any(np.abs(u) > vmax * (1 + 1e-9)):
            counts["vel"] += 1
        if safe.ssm is not None:
            s_min = min(s_min, safe.ssm.scale)
        ra, rb, rr = robot_caps()
        ha, hb = human
        gt = float(
            capsule_distances(
                ra[:, None], rb[:, None], rr[:, None], ha[None], hb[None], motion.model.radii[None]
            ).min()
        )
        d_min = min(d_min, gt)
        counts["collisions"] += gt <= 0.0
        stops_before = sim.hard_stops
        sim.step(u if np.isfinite(u).all() else np.zeros_like(u))
        q = sim.q
        counts["jl"] += int(
            sim.hard_stops > stops_before or np.any(q < robot.lower) or np.any(q > robot.upper)
        )
    log.incidents = list(layer.incidents)
    if cfg.log_dir is not None:
        log.save(Path(cfg.log_dir) / f"scenario_{index:04d}.npz")
    return ScenarioResult(
        index, kinect, plan.kinds, speed, cycles, int(counts["collisions"]), d_min,
        counts["nonfinite"], counts["vel"], counts["jl"], layer.stops, layer.overruns,
        log.count, len(layer.incidents), s_min,
    )  # fmt: skip


def run_soak(
    cfg: SoakConfig,
    *,
    progress: bool | None = None,
    first: int = 0,
    partial: str | Path | None = None,
) -> dict[str, Any]:
    """Run every scenario of ``cfg``; return the soak JSON document.

    Keys (the issue's, exactly): ``scenarios``, ``collisions``, ``min_distance_m``,
    ``nonfinite_commands``, ``velocity_limit_violations``, ``joint_limit_violations``,
    ``watchdog_stops``, ``overruns``, ``log_records``, ``cycles``; plus ``details``
    (parameters, wall time, per-fault and per-path counts).

    Args:
        cfg: The soak parameters.
        progress: Draw a progress bar (default: on a terminal).
        first: Index of the first scenario (to split a soak over processes: the scenarios
            ``first … first + cfg.scenarios − 1`` are the same in any split).
        partial: Rewrite the JSON document there after every scenario.
    """
    robot = load_robot("dia10_left")
    results: list[ScenarioResult] = []
    t_start = time.perf_counter()
    with Progress(cfg.scenarios, "soak", enabled=progress) as bar:
        for i in range(cfg.scenarios):
            results.append(run_scenario(robot, cfg, first + i))
            bar.update(i + 1)
            if partial is not None:
                doc = summarise(results, cfg, time.perf_counter() - t_start)
                Path(partial).write_text(json.dumps(doc, indent=2, default=str) + "\n")
    return summarise(results, cfg, time.perf_counter() - t_start)


def summarise(results: list[ScenarioResult], cfg: SoakConfig, wall: float) -> dict[str, Any]:
    """The soak JSON document of ``results`` (see :func:`run_soak`)."""
    faults: dict[str, int] = {}
    for r in results:
        for f in r.faults:
            faults[f] = faults.get(f, 0) + 1
    collided = [r.index for r in results if r.collisions]
    params = asdict(cfg)
    return {
        "scenarios": len(results),
        "collisions": int(sum(r.collisions for r in results)),
        "min_distance_m": float(min(r.min_distance_m for r in results)),
        "nonfinite_commands": int(sum(r.nonfinite_commands for r in results)),
        "velocity_limit_violations": int(sum(r.velocity_limit_violations for r in results)),
        "joint_limit_violations": int(sum(r.joint_limit_violations for r in results)),
        "watchdog_stops": int(sum(r.watchdog_stops for r in results)),
        "overruns": int(sum(r.overruns for r in results)),
        "log_records": int(sum(r.log_records for r in results)),
        "cycles": int(sum(r.cycles for r in results)),
        "details": {
            "wall_time_s": wall,
            "parameters": params,
            "kinect_scenarios": int(sum(r.kinect for r in results)),
            "scenarios_with_collision": collided,
            "faults_injected": faults,
            "incidents": int(sum(r.incidents for r in results)),
            "min_ssm_scale": float(min(r.min_ssm_scale for r in results)),
            "max_human_speed_m_s": float(max(r.human_speed for r in results)),
        },
    }

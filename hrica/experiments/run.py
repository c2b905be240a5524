"""Closed-loop runs of the paper's experiments: simulated robot, controller, human, Kinect.

Per control cycle (``dt = 1/control_rate_hz``, 500 Hz):

1. θ measured → ``state.update``; (t, θ) appended to the joint history.
2. At the sensor rate (30 Hz) the synthetic Kinect captures the scene at t with the robot at
   θ(t); the perception pipeline turns the frame into obstacles, which become available to the
   controller after ``perception_latency_s`` (like the real thing, the controller always uses
   the latest obstacles it has).
3. The controller computes u; the simulated robot integrates it for dt (eq 1).
4. Ground truth: the distance between the robot's and the human's capsules.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from .._progress import Progress
from ..control.avoidance import AvoidanceController, AvoidanceStep
from ..exceptions import InvalidParameterError
from ..geometry import capsule_distances
from ..obstacles import Obstacle
from ..references.sample import ReferenceSample
from ..robots.registry import load_robot
from ..sim import SimulatedRobot
from ..state import RobotState
from .metrics import RunLog, compute_metrics
from .tasks import experiment_reference, experiment_start

__all__ = [
    "CycleInfo",
    "ExperimentConfig",
    "ExperimentResult",
    "build_controller",
    "run_experiment",
    "validate_config",
]

FILTERS = ("spheres", "capsules", "cylinders", "exact")
DISTANCES = ("exact", "spheres")
SAFETY_PROFILES = ("off", "ssm")


@dataclass(frozen=True)
class ExperimentConfig:
    """Settings of one run; the defaults are the paper's (§VI).

    Attributes:
        number: 1 (regulation at p0 while the operator walks toward the robot and away) or
            2 (rectangle of four waypoints while the operator approaches repeatedly).
        robot: Robot name for :func:`hrica.load_robot`.
        duration_s: Simulated time [s] (default 20 s for 1, 24 s for 2: two loops).
        control_rate_hz: Controller rate [Hz] (500).
        human: Simulate the operator and the synthetic Kinect.
        avoidance: Use the link potential and the end-effector repulsion.
        filter: Robot-body filter of the perception (``spheres``, ``capsules``, ``cylinders``,
            ``exact``).
        distance: Link–obstacle distances (``exact`` Coal or the paper's ``spheres``).
        sensor_rate_hz: Depth frame rate [Hz] (30).
        perception_latency_s: Delay from capture to obstacles available [s] (one frame).
        resolution: Kinect resolution, ``"320x240"`` (the paper's) or ``"640x480"``.
        noise: Kinect v1 depth noise on or off.
        velocity_aware: Use the velocity-aware end-effector escape.
        kp, ko, alpha: Gains of the kinematic controller.
        seed: Seed of every random draw (sensor noise).
        safety: ``"off"`` (the paper's controller, default) or ``"ssm"`` (the safe profile:
            :class:`~hrica.safety.SafetyLayer` with the perception watchdog, the ISO/TS 15066
            speed-and-separation monitor and the stop ramp).
        watchdog_max_age_s: Max age of obstacle data in the safe profile [s].
    """

    number: int = 1
    robot: str = "dia10_left"
    duration_s: float | None = None
    control_rate_hz: float = 500.0
    human: bool = True
    avoidance: bool = True
    filter: str = "exact"
    distance: str = "exact"
    sensor_rate_hz: float = 30.0
    perception_latency_s: float = 1.0 / 30.0
    resolution: str = "320x240"
    noise: bool = True
    velocity_aware: bool = False
    kp: float = 70.0
    ko: float = 70.0
    alpha: float = -1e-2
    seed: int = 0
    safety: str = "off"
    watchdog_max_age_s: float = 0.1
    extra: dict[str, Any] = field(default_factory=dict)

    def resolved_duration(self) -> float:
        """The duration [s], with the per-experiment default filled in."""
        if self.duration_s is not None:
            return float(self.duration_s)
        return 20.0 if self.number == 1 else 24.0


class CycleInfo(NamedTuple):
    """What an observer (a viewer, a recorder) sees at the end of each cycle.

    Attributes:
        k: Cycle index. t: Time [s]. state: Robot state at θ(t).
        reference: The reference sample at t. step: The controller's output.
        perception: The newest perception result, or ``None`` if none arrived this cycle.
        humans: Ground-truth human capsules at t (empty without a human).
        human_poses: The operators' poses at t (:class:`~hrica.scene.HumanPose`), for meshes.
    """

    k: int
    t: float
    state: RobotState
    reference: ReferenceSample
    step: AvoidanceStep
    perception: Any
    humans: list[Any]
    human_poses: list[Any] = []  # noqa: RUF012 (NamedTuple default, never mutated)


@dataclass
class ExperimentResult:
    """A finished run: its configuration, metrics (the JSON contract) and the full log."""

    config: ExperimentConfig
    metrics: dict[str, float | int]
    log: RunLog
    reference_path: np.ndarray | None = None

    def to_json_dict(self) -> dict[str, Any]:
        """The stable JSON document (see the README)."""
        c = self.config
        rate = c.control_rate_hz
        doc: dict[str, Any] = {
            "experiment": c.number,
            "robot": c.robot,
            "avoidance": c.avoidance,
            "human": c.human,
            "duration_s": c.resolved_duration(),
            "control_rate_hz": int(rate) if float(rate).is_integer() else rate,
            "seed": c.seed,
        }
        if c.human:
            doc.update(filter=c.filter, distance=c.distance, sensor_rate_hz=c.sensor_rate_hz)
        doc["metrics"] = {k: _json_number(v) for k, v in self.metrics.items()}
        return doc

    def write_json(self, path: str | Path) -> Path:
        """Write :meth:`to_json_dict` to ``path``."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_json_dict(), indent=2) + "\n")
        return path


def _json_number(v: float | int) -> float | int | None:
    """JSON has no inf/NaN: a distance that never came in range is reported as null."""
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v


def validate_config(config: ExperimentConfig) -> None:
    """Raise :class:`~hrica.InvalidParameterError` for a configuration no run can use."""
    if config.number not in (1, 2):
        raise InvalidParameterError(f"experiment number must be 1 or 2, got {config.number!r}")
    if not config.resolved_duration() > 0:
        raise InvalidParameterError(f"duration_s must be > 0, got {config.duration_s!r}")
    if not config.control_rate_hz > 0:
        raise InvalidParameterError(f"control_rate_hz must be > 0, got {config.control_rate_hz!r}")
    if config.filter not in FILTERS:
        raise InvalidParameterError(f"filter must be one of {FILTERS}, got {config.filter!r}")
    if config.distance not in DISTANCES:
        raise InvalidParameterError(f"distance must be one of {DISTANCES}, got {config.distance!r}")
    if config.safety not in SAFETY_PROFILES:
        raise InvalidParameterError(
            f"safety must be one of {SAFETY_PROFILES}, got {config.safety!r}"
        )
    if not config.sensor_rate_hz > 0 or config.perception_latency_s < 0:
        raise InvalidParameterError("sensor_rate_hz must be > 0 and perception_latency_s ≥ 0")


class _Sensing:
    """The operator, the synthetic Kinect and the perception pipeline of one run."""

    def __init__(self, config: ExperimentConfig, robot: Any) -> None:
        from ..perception.joint_history import JointHistory
        from ..perception.pipeline import Perception
        from ..scene import KinectNoise, Scene, SyntheticKinect
        from .tasks import experiment_camera, experiment_human

        motion = experiment_human(config.number)
        self.motion = motion
        self.leave_time = float(motion.duration)
        self.scene = Scene.paper(robot, [motion])
        camera = experiment_camera(config.resolution)
        noise = KinectNoise() if config.noise else KinectNoise.off()
        self.kinect = SyntheticKinect(camera, noise, seed=config.seed)
        self.perception = Perception(robot, camera, method=config.filter)
        self.history = JointHistory(robot.nq, capacity=512)
        self.period = 1.0 / config.sensor_rate_hz
        self.latency = config.perception_latency_s
        self.next_capture = 0.0
        self.pending: list[tuple[float, Any]] = []
        self.obstacles: list[Obstacle] = []
        self.frame_times: list[float] = []
        self.radii = motion.model.radii
        self.keep_digests = config.safety != "off"
        self.digests: dict[float, bytes] = {}

    def human_segments(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.motion.model.segments(self.motion.pose(t))

    def tick(self, t: float, q: np.ndarray) -> Any:
        """Advance to time t with the robot at q; return a perception result that arrived."""
        self.history.append(t, q)
        if t + 1e-12 >= self.next_capture:
            self.next_capture += self.period
            frame = self.kinect.render(self.scene, t, q)
            t0 = time.perf_counter()
            result = self.perception.process(frame.depth, frame.stamp, self.history)
            self.frame_times.append(time.perf_counter() - t0)
            if self.keep_digests:
                from ..safety import PerceptionWatchdog

                self.digests[float(frame.stamp)] = PerceptionWatchdog.fingerprint(frame.depth)
            self.pending.append((t + self.latency, result))
        arrived = None
        while self.pending and self.pending[0][0] <= t + 1e-12:
            arrived = self.pending.pop(0)[1]
            self.obstacles = list(arrived.obstacles)
        return arrived


def build_controller(config: ExperimentConfig, robot: Any) -> AvoidanceController:
    """The controller a run of ``config`` uses (the paper's gains unless overridden)."""
    return AvoidanceController(
        robot,
        avoidance=config.avoidance,
        distance=config.distance,  # type: ignore[arg-type]
        kp=config.kp,
        ko=config.ko,
        alpha=config.alpha,
        velocity_aware=config.velocity_aware,
        dt=1.0 / config.control_rate_hz,
    )


def run_experiment(
    config: ExperimentConfig,
    *,
    progress: bool | None = None,
    observer: Callable[[CycleInfo], None] | None = None,
    safety_log: str | Path | None = None,
) -> ExperimentResult:
    """Run Experiment ``config.number`` closed loop and return its metrics and log.

    Args:
        config: The settings.
        progress: Draw a progress bar (default: when stderr is a terminal).
        observer: Called with a :class:`CycleInfo` at the end of every cycle (a viewer).
        safety_log: Write the per-cycle safety log (:class:`~hrica.safety.SafetyLog`) there.
    """
    validate_config(config)
    robot = load_robot(config.robot)
    dt = 1.0 / config.control_rate_hz
    cycles = round(config.resolved_duration() / dt)
    sim = SimulatedRobot(robot, experiment_start(config.number, robot), dt)
    state = RobotState(robot, sim.q)
    controller = build_controller(config, robot)
    reference = experiment_reference(config.number, robot)
    sensing = _Sensing(config, robot) if config.human else None
    link_names = [li.name for li in controller.field.calculator(state).links]
    log = RunLog.allocate(cycles, robot.nq, link_names)
    safe_run = _SafeRun(config, controller, link_names, safety_log)
    # every robot capsule (moving or not) takes part in the ground truth
    with Progress(cycles, f"experiment {config.number}", enabled=progress) as bar:
        for k in range(cycles):
            t = k * dt
            state.update(sim.q)
            arrived = sensing.tick(t, state.q) if sensing is not None else None
            obstacles = sensing.obstacles if sensing is not None else []
            ref = reference.sample(t)
            t0 = time.perf_counter()
            if safe_run.layer is not None:
                u_send, step = safe_run.step(state, ref, obstacles, t, arrived, sensing, t0)
            elif config.avoidance:
                step = controller.step(state, ref, obstacles)
            else:  # the paper's runs without avoidance: distances are still measured
                step = controller.step(state, ref)
            log.cycle_time[k] = time.perf_counter() - t0
            if safe_run.layer is None:
                u_send = step.u
                safe_run.record(t, state, step, len(obstacles), log.cycle_time[k])
            if step.field is not None:
                log.link_distance[k] = step.field.distances.nearest_in_range()
            elif obstacles:
                d = controller.field.calculator(state).compute(state, obstacles)
                log.link_distance[k] = d.nearest_in_range()
            humans: list[Any] = []
            poses: list[Any] = []
            if sensing is not None:
                ha, hb = sensing.human_segments(t)
                caps = state.capsules()
                ra = np.array([c.a for c in caps])[:, None]
                rb = np.array([c.b for c in caps])[:, None]
                rr = np.array([c.radius for c in caps])[:, None]
                log.human_distance[k] = float(
                    capsule_distances(ra, rb, rr, ha[None], hb[None], sensing.radii[None]).min()
                )
                if observer is not None:
                    humans = sensing.motion.capsules(t)
                    poses = [sensing.motion.pose(t)]
            if step.repulsion is not None:
                log.f_r_norm[k] = float(np.linalg.norm(step.repulsion.f_r))
            res = step.control
            log.t[k] = t
            log.q[k] = state.q
            log.u[k] = u_send
            log.p_d[k] = ref.p_d
            log.e_p[k] = res.e_p
            log.p[k] = ref.p_d - res.e_p
            log.e_qv_norm[k] = res.orientation_error_norm
            if observer is not None:
                observer(CycleInfo(k, t, state, ref, step, arrived, humans, poses))
            sim.step(u_send)
            if k % 250 == 0:
                bar.update(k)
    metrics = compute_metrics(log, robot.lower, robot.upper, robot.velocity_limit)
    metrics["cycle_time_median_us"] = float(np.median(log.cycle_time) * 1e6)
    metrics["cycle_time_p99_us"] = float(np.percentile(log.cycle_time, 99) * 1e6)
    if sensing is not None:
        hd = log.human_distance
        metrics["min_human_distance_m"] = float(np.min(hd))
        metrics["time_below_0.1m_s"] = float(np.sum(hd < 0.1) * dt)
        metrics["min_link_obstacle_distance_m"] = float(np.min(log.link_distance))
        after = log.t >= sensing.leave_time + 2.0
        e = np.linalg.norm(log.e_p, axis=1)
        metrics["position_error_after_human_leaves_m"] = (
            float(e[after].max()) if after.any() else float("nan")
        )
        metrics["human_leaves_at_s"] = sensing.leave_time
        ft = np.array(sensing.frame_times)
        metrics["perception_frames"] = len(ft)
        metrics["perception_time_median_ms"] = float(np.median(ft) * 1e3)
    metrics.update(safe_run.finish())
    path = reference.path() if hasattr(reference, "path") else None
    return ExperimentResult(config, metrics, log, path)


class _SafeRun:
    """The optional safety layer and safety log of a run (nothing when both are off)."""

    def __init__(self, config: ExperimentConfig, controller, links, path) -> None:
        from ..safety import PerceptionWatchdog, SafetyLayer, SpeedSeparationMonitor
        from ..safety.log import SafetyLog

        self.layer = None
        if config.safety == "ssm":
            watchdog = (
                PerceptionWatchdog(config.watchdog_max_age_s, detect_frozen=config.noise)
                if config.human
                else None
            )
            ssm = SpeedSeparationMonitor(controller.robot)
            self.layer = SafetyLayer(controller, ssm=ssm, watchdog=watchdog)
        self.avoidance = config.avoidance
        self.path = path
        self.log = SafetyLog(controller.robot.nq, links) if path is not None else None
        self.scale_min = 1.0
        self.last: AvoidanceStep | None = None

    def step(self, state, ref, obstacles, t, arrived, sensing, t0):
        layer = self.layer
        if arrived is not None and layer.watchdog is not None:
            n_pix = int(np.prod(sensing.kinect.camera.shape))
            d = layer.controller.field.calculator(state).compute(state, arrived.obstacles)
            layer.watchdog.observe(
                arrived.stamp,
                digest=sensing.digests.pop(float(arrived.stamp), None),
                n_pixels=n_pix,
                n_invalid=arrived.n_invalid,
                n_blank=arrived.n_no_measurement,
                intrusion=bool(d.contact.any()),
            )
        safe = layer.step(state, ref, obstacles if self.avoidance else (), t)
        elapsed = time.perf_counter() - t0
        overrun = elapsed > layer.overrun_budget
        u = layer.finish_cycle(elapsed)
        self.scale_min = min(self.scale_min, safe.scale)
        if self.log is not None:
            self.log.record(t, state.q, safe, obstacles=len(obstacles), cycle_time=elapsed,
                            overrun=overrun, u=u)  # fmt: skip
        step = safe.step
        if step is None:  # the controller failed this cycle: report the last good terms
            if self.last is None:
                step = AvoidanceStep(u, layer.controller.kinematic.step(state, ref), None, None)
            else:
                step = self.last._replace(u=u)
        self.last = step
        return u, step

    def record(self, t, state, step, n_obstacles, cycle_time) -> None:
        if self.log is None:
            return
        from ..safety.layer import CycleMode, SafeStep

        n = state.n
        safe = SafeStep(step.u, step.u, step, None, None, CycleMode.NOMINAL, np.zeros(n, bool))
        self.log.record(t, state.q, safe, obstacles=n_obstacles, cycle_time=cycle_time)

    def finish(self) -> dict[str, float | int]:
        out: dict[str, float | int] = {}
        if self.layer is not None:
            wd = self.layer.watchdog
            out.update(
                safety_watchdog_stops=self.layer.stops,
                safety_overruns=self.layer.overruns,
                safety_incidents=len(self.layer.incidents),
                safety_ssm_scale_min=self.scale_min,
                safety_frames_rejected=sum(wd.rejected.values()) if wd is not None else 0,
            )
        if self.log is not None:
            if self.layer is not None:
                self.log.incidents = list(self.layer.incidents)
            self.log.save(self.path)
            out["safety_log_records"] = self.log.count
        return out


def config_dict(config: ExperimentConfig) -> dict[str, Any]:
    """The configuration as a plain dict (for logs)."""
    return asdict(config)

r"""The paper's experiments against a remote robot (Robot Raconteur), in real time.

``hrica experiment 1|2 --robot-url rr+tcp://127.0.0.1:PORT/?service=robot``. The robot
integrates eq 1 on its own 500 Hz clock; this process is the controller PC of the paper:

1. Connect (:class:`~hrica.rr.RemoteRobot`: ``robot_info`` checked against the model,
   velocity mode). The sensing worker (:class:`~.sensing_worker.SensingWorker`: operator,
   synthetic Kinect, perception) is started *before*, in its own process.
2. Move the robot in joint space to the experiment's start θ(0) (a real robot is wherever
   it was left), u = clip(k (θ(0) − θ), ±u_max/2).
3. The experiment: :func:`~hrica.rr.run_remote_loop` at 500 Hz on absolute deadlines, with
   the loop's wall-clock time t for the reference, the operator and the Kinect. Per cycle,
   *before* u is computed: (t, θ) goes into the worker's shared ring. *After* u is sent (in
   the cycle's slack): a newly arrived frame is picked up, and at most one cluster octree per
   cycle is built (``Obstacle.from_points``, ≈ 1 ms); the new obstacle set replaces the old one
   once complete, so the controller always uses the newest complete set, and a frame older
   than the set in use is dropped. Perception latency = t (set in use) − capture stamp.
4. Ground truth (robot capsules vs the operator's capsules) is computed after the run from
   the logged (t, θ) — the same quantities as :func:`~hrica.experiments.run_experiment`,
   kept out of the real-time loop.

Faults: a lost service (killed, network cut) raises :class:`~hrica.rr.ServiceLostError`
within ``stale_timeout``; the robot is halted (best effort), the worker process is stopped
and reaped, and the error propagates (the CLI prints it and exits non-zero).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from .._progress import Progress
from ..control.avoidance import AvoidanceController
from ..exceptions import HricaError
from ..geometry import capsule_distances
from ..obstacles import Obstacle
from ..robots.registry import load_robot
from ..state import RobotState
from .metrics import RunLog, compute_metrics
from .run import (
    ExperimentConfig,
    ExperimentResult,
    build_controller,
    validate_config,
)
from .sensing_worker import FrameClusters, SensingWorker
from .tasks import experiment_human, experiment_reference, experiment_start

__all__ = ["RemoteExperimentResult", "StartMoveError", "move_to", "run_remote_experiment"]

#: Environment variables with the credentials of an authenticated robot service.
USERNAME_ENV, PASSWORD_ENV = "HRICA_RR_USERNAME", "HRICA_RR_PASSWORD"


class StartMoveError(HricaError, RuntimeError):
    """The remote robot did not reach the experiment's start configuration in time."""


@dataclass
class RemoteExperimentResult(ExperimentResult):
    """A run against a remote robot: :class:`ExperimentResult` plus the real-time figures.

    Attributes:
        robot_url: The robot's URL.
        loop_rate_hz: Achieved control loop rate [Hz].
        overrun_fraction: Fraction of cycles that ended after their deadline.
        perception_latency_s: Capture → obstacles in use, one entry per frame used [s].
    """

    robot_url: str = ""
    loop_rate_hz: float = float("nan")
    overrun_fraction: float = float("nan")
    perception_latency_s: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def to_json_dict(self) -> dict[str, Any]:
        """The local document plus ``robot_url``, ``loop_rate_hz`` and ``overrun_fraction``."""
        doc = super().to_json_dict()
        doc["robot_url"] = self.robot_url
        doc["loop_rate_hz"] = round(float(self.loop_rate_hz), 3)
        doc["overrun_fraction"] = round(float(self.overrun_fraction), 6)
        return doc


class _JointStep(NamedTuple):
    u: np.ndarray


class _JointMove:
    """u = clip(k (θ* − θ), ±u_max · ratio): a joint-space move for :func:`run_remote_loop`."""

    def __init__(self, target: np.ndarray, vmax: np.ndarray, gain: float, ratio: float) -> None:
        self.target, self.limit, self.gain = target, vmax * ratio, gain

    def step(self, state: RobotState, reference: Any, **_: Any) -> _JointStep:
        return _JointStep(np.clip(self.gain * (self.target - state.q), -self.limit, self.limit))


class _Hold:
    def sample(self, t: float) -> None:
        return None


def move_to(
    remote: Any,
    q_target: np.ndarray,
    *,
    tolerance: float = 1e-4,
    gain: float = 10.0,
    speed_ratio: float = 0.5,
    timeout_s: float = 20.0,
    rate_hz: float = 500.0,
) -> float:
    """Drive the remote robot to ``q_target`` [rad], shape (n,), in joint space.

    u = clip(``gain`` (θ* − θ), ±``speed_ratio`` u_max) until max |θ* − θ| ≤ ``tolerance``
    [rad]; the robot is then commanded u = 0 (it stays in velocity mode).

    Returns:
        The remaining max |θ* − θ| [rad].

    Raises:
        StartMoveError: not within ``tolerance`` after ``timeout_s``.
        ServiceLostError, RobotFaultError: from the loop.
    """
    from ..rr import run_remote_loop

    robot = remote.robot
    target = np.clip(np.asarray(q_target, dtype=float), robot.lower, robot.upper)
    move = _JointMove(target, robot.velocity_limit, gain, speed_ratio)
    err = [np.inf]

    def reached(cycle: Any) -> bool:
        err[0] = float(np.max(np.abs(target - cycle.state.q)))
        return err[0] > tolerance

    run_remote_loop(remote, move, _Hold(), timeout_s, rate_hz, on_cycle=reached)
    if err[0] > tolerance:
        raise StartMoveError(
            f"the robot at {remote.url} is still {err[0]:.3g} rad from the start configuration "
            f"after {timeout_s} s (tolerance {tolerance} rad)"
        )
    return err[0]


class _Timed:
    """The controller, with the time of each ``step`` recorded (``RunLog.cycle_time``)."""

    def __init__(self, controller: AvoidanceController) -> None:
        self.controller = controller
        self.last_s = 0.0

    def step(self, state: RobotState, reference: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        out = self.controller.step(state, reference, **kwargs)
        self.last_s = time.perf_counter() - t0
        return out


class _ObstacleFeed:
    """Frames from the worker → complete obstacle sets, one octree built per :meth:`work`."""

    def __init__(self, worker: SensingWorker) -> None:
        self.worker = worker
        self.current: list[Obstacle] = []
        self.current_stamp = -np.inf
        self.sets: list[list[Obstacle]] = [[]]
        """Every obstacle set used, in order (index 0: none yet)."""
        self.latency: list[float] = []
        self.build_s: list[float] = []
        self.render_ms: list[float] = []
        self.process_ms: list[float] = []
        self.dropped = 0
        self._frame: FrameClusters | None = None
        self._built: list[Obstacle] = []

    def work(self, t: float) -> None:
        """Pick up a newer frame; build one octree of the pending one; swap when complete."""
        new = self.worker.latest()
        if new is not None:
            if new.stamp <= self.current_stamp:
                self.dropped += 1
            else:
                if self._frame is not None:
                    self.dropped += 1  # superseded before it was complete
                self._frame, self._built = new, []
                self.render_ms.append(new.render_ms)
                self.process_ms.append(new.process_ms)
        f = self._frame
        if f is None:
            return
        k = len(self._built)
        if k < len(f.points):
            t0 = time.perf_counter()
            self._built.append(
                Obstacle.from_points(
                    f.points[k],
                    f.resolution,
                    velocity=f.velocities[k],
                    label=f.labels[k],
                    stamp=f.stamp,
                )
            )
            self.build_s.append(time.perf_counter() - t0)
        if len(self._built) == len(f.points):
            self.current, self.current_stamp = self._built, f.stamp
            self.sets.append(self.current)
            self.latency.append(t - f.stamp)
            self._frame, self._built = None, []


def _trim(log: RunLog, k: int) -> RunLog:
    return RunLog(
        log.t[:k], log.q[:k], log.u[:k], log.p[:k], log.p_d[:k], log.e_p[:k],
        log.e_qv_norm[:k], log.cycle_time[:k], log.link_distance[:k], log.human_distance[:k],
        log.f_r_norm[:k], list(log.link_names),
    )  # fmt: skip


def run_remote_experiment(
    config: ExperimentConfig,
    url: str,
    progress: bool | None = None,
    *,
    username: str | None = None,
    password: str | None = None,
    stale_timeout: float = 0.25,
    connect_timeout: float = 5.0,
    worker_nice: int = 0,
) -> RemoteExperimentResult:
    """Run Experiment ``config.number`` in real time on the robot at ``url``.

    Args:
        config: The settings (``perception_latency_s`` is not used: the latency is real,
            and reported).
        url: Robot Raconteur URL of a robot implementing
            ``com.robotraconteur.robotics.robot.Robot``.
        progress: Draw a progress bar (default: when stderr is a terminal).
        username, password: Credentials of an authenticated service (default: the
            environment variables ``HRICA_RR_USERNAME`` / ``HRICA_RR_PASSWORD``).
        stale_timeout: No new robot state for this long [s] counts as a lost service.
        connect_timeout: Longest wait to connect [s].
        worker_nice: Priority decrement of the perception process (measured under load:
            10 starved it to 2–3 frames/s with no gain in loop rate, so 0).

    Raises:
        InvalidParameterError: a bad configuration.
        RobotConnectionError, RobotAuthenticationError, RobotMismatchError: connecting.
        ServiceLostError, RobotFaultError: the robot went away or faulted during the run.
        StartMoveError: the robot did not reach θ(0).
        SensingWorkerError: the perception process failed.
    """
    validate_config(config)
    from ..rr import RemoteRobot, run_remote_loop

    robot = load_robot(config.robot)
    rate = config.control_rate_hz
    dt = 1.0 / rate
    duration = config.resolved_duration()
    username = username if username is not None else os.environ.get(USERNAME_ENV)
    password = password if password is not None else os.environ.get(PASSWORD_ENV)
    controller = build_controller(config, robot)
    timed = _Timed(controller)
    reference = experiment_reference(config.number, robot)
    link_names = [li.name for li in controller.field.calculator(RobotState(robot)).links]
    capacity = int(np.ceil(duration * rate)) + 16
    log = RunLog.allocate(capacity, robot.nq, link_names)
    set_index = np.zeros(capacity, dtype=np.int64)
    worker = SensingWorker(config, robot.nq, nice=worker_nice) if config.human else None
    feed = _ObstacleFeed(worker) if worker is not None else None
    count = [0]
    try:
        with (
            RemoteRobot(
                url,
                robot,
                username=username,
                password=password,
                stale_timeout=stale_timeout,
                connect_timeout=connect_timeout,
            ) as remote,
            Progress(capacity, f"experiment {config.number} @ {url}", progress) as bar,
        ):
            move_to(remote, experiment_start(config.number, robot), rate_hz=rate)

            def before_step(t: float, state: RobotState) -> dict[str, Any]:
                if feed is None:
                    return {}
                feed.worker.push(t, state.q)
                return {"obstacles": feed.current} if config.avoidance else {}

            def after_send(c: Any) -> bool:
                k = c.k
                if k >= capacity:
                    return False
                step = c.result
                res = step.control
                log.t[k] = c.t
                log.q[k] = c.robot_state.q
                log.u[k] = step.u
                sample_p_d = reference.sample(c.t).p_d
                log.p_d[k] = sample_p_d
                log.e_p[k] = res.e_p
                log.p[k] = sample_p_d - res.e_p
                log.e_qv_norm[k] = res.orientation_error_norm
                log.cycle_time[k] = timed.last_s
                if step.field is not None:
                    log.link_distance[k] = step.field.distances.nearest_in_range()
                if step.repulsion is not None:
                    log.f_r_norm[k] = float(np.linalg.norm(step.repulsion.f_r))
                if feed is not None:
                    set_index[k] = len(feed.sets) - 1
                    feed.work(c.t)
                count[0] = k + 1
                if k % 250 == 0:
                    bar.update(k)
                return True

            stats = run_remote_loop(
                remote,
                timed,
                reference,
                duration,
                rate,
                on_cycle=after_send,
                step_kwargs=before_step,
            )
    finally:
        if worker is not None:
            worker.close()
    k = count[0]
    if k == 0:
        raise HricaError(f"the run against {url} completed no control cycle")
    log = _trim(log, k)
    metrics = compute_metrics(log, robot.lower, robot.upper, robot.velocity_limit)
    metrics["cycle_time_median_us"] = float(np.median(log.cycle_time) * 1e6)
    metrics["cycle_time_p99_us"] = float(np.percentile(log.cycle_time, 99) * 1e6)
    metrics["loop_cycles"] = int(stats.cycles)
    metrics["loop_overruns"] = int(stats.overruns)
    metrics["loop_work_median_us"] = float(stats.work_median_us)
    metrics["loop_work_p99_us"] = float(stats.work_p99_us)
    latency = np.zeros(0)
    if feed is not None:
        _ground_truth(robot, config, controller, log, feed.sets, set_index[:k])
        latency = np.asarray(feed.latency)
        hd = log.human_distance
        metrics["min_human_distance_m"] = float(np.min(hd))
        step_s = np.diff(log.t, append=log.t[-1] + dt)  # real cycle durations [s]
        metrics["time_below_0.1m_s"] = float(np.sum(step_s[hd < 0.1]))
        metrics["min_link_obstacle_distance_m"] = float(np.min(log.link_distance))
        leave = float(experiment_human(config.number).duration)
        after = log.t >= leave + 2.0
        e = np.linalg.norm(log.e_p, axis=1)
        metrics["position_error_after_human_leaves_m"] = (
            float(e[after].max()) if after.any() else float("nan")
        )
        metrics["human_leaves_at_s"] = leave
        metrics["perception_frames"] = len(feed.process_ms)
        metrics["perception_frames_used"] = len(latency)
        metrics["perception_frames_dropped"] = int(feed.dropped)
        metrics["perception_time_median_ms"] = _median(feed.process_ms)
        metrics["render_time_median_ms"] = _median(feed.render_ms)
        metrics["perception_latency_median_ms"] = _median(latency * 1e3)
        metrics["perception_latency_p99_ms"] = (
            float(np.percentile(latency, 99) * 1e3) if latency.size else float("nan")
        )
        metrics["octree_build_median_ms"] = _median(np.asarray(feed.build_s) * 1e3)
    path = reference.path() if hasattr(reference, "path") else None
    return RemoteExperimentResult(
        config,
        metrics,
        log,
        path,
        robot_url=url,
        loop_rate_hz=stats.loop_rate_hz,
        overrun_fraction=stats.overrun_fraction,
        perception_latency_s=latency,
    )


def _median(x: Any) -> float:
    a = np.asarray(x, dtype=float)
    return float(np.median(a)) if a.size else float("nan")


def _ground_truth(
    robot: Any,
    config: ExperimentConfig,
    controller: AvoidanceController,
    log: RunLog,
    sets: list[list[Obstacle]],
    set_index: np.ndarray,
) -> None:
    """Fill ``log.human_distance`` (and, without avoidance, ``log.link_distance``) offline.

    The robot's capsules at θ_k and the operator's at t_k, for every logged cycle k; the
    capsule–capsule distances are evaluated in chunks of cycles at once.
    """
    motion = experiment_human(config.number)
    radii = motion.model.radii
    state = RobotState(robot)
    calculator = None if config.avoidance else controller.field.calculator(state)
    K = len(log.t)
    state.update(log.q[0])
    n_caps = len(state.capsules())
    ra, rb = np.empty((K, n_caps, 3)), np.empty((K, n_caps, 3))
    ha, hb = np.empty((K, len(radii), 3)), np.empty((K, len(radii), 3))
    rr = np.array([c.radius for c in state.capsules()])
    for k in range(K):
        state.update(log.q[k])
        caps = state.capsules()
        ra[k] = [c.a for c in caps]
        rb[k] = [c.b for c in caps]
        ha[k], hb[k] = motion.model.segments(motion.pose(float(log.t[k])))
        obstacles = sets[set_index[k]]
        if calculator is not None and obstacles:
            d = calculator.compute(state, obstacles)
            log.link_distance[k] = d.nearest_in_range()
    for s in range(0, K, 512):
        e = slice(s, min(s + 512, K))
        d = capsule_distances(
            ra[e, :, None], rb[e, :, None], rr[None, :, None],
            ha[e, None], hb[e, None], radii[None, None],
        )  # fmt: skip
        log.human_distance[e] = d.min(axis=(1, 2))

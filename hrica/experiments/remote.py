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
   the cycle's slack, when more than 1 ms of the period is left, or at least every 5th cycle:
   :class:`SlackGate`): a newly arrived frame is picked up, and at most one cluster octree per
   cycle is built (``Obstacle.from_points``, ≈ 1 ms); the new obstacle set replaces the old one
   once complete and due, so the controller always uses the newest complete set, and a frame
   older than the set in use is dropped. **Latency budget**: a complete set is put in use at
   ``stamp + config.perception_latency_s`` (the local run's latency, one 30 Hz frame), or at
   once when it is complete later than that (``perception_late_frames``); 0 uses every set as
   soon as it is complete. Perception latency = t (set in use) − capture stamp; the frame's
   age at each stage (capture → the worker takes the sample → rendered → perceived → received
   → octrees built → in use) is in the ``frame_age_*`` metrics (:func:`frame_age_metrics`).
4. Ground truth (robot capsules vs the operator's capsules) is computed after the run from
   the logged (t, θ) — the same quantities as :func:`~hrica.experiments.run_experiment`,
   kept out of the real-time loop.

The loop itself is :func:`hrica.runner.run`, the same as in simulation; this module holds
only the Robot Raconteur parts: :class:`RemoteDriver` (the robot strategy: connect, move to
θ(0), :func:`~hrica.rr.run_remote_loop` on the wall clock) and :class:`WorkerSensing` (the
sensing strategy: frames from the worker process, octrees built in the cycles' slack).

Faults: late robot states are ridden through (u = 0 until fresh states flow, counted in
``loop_holds``); a lost service (killed, network cut) raises :class:`~hrica.rr.ServiceLostError`
within ``loss_timeout``; the robot is halted (best effort), the worker process is stopped
and reaped, and the error propagates (the CLI prints it and exits non-zero).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..exceptions import HricaError
from ..obstacles import Obstacle
from ..runner import Frame, ProgressObserver, SafetyLogObserver
from ..state import RobotState
from .run import (
    ExperimentConfig,
    ExperimentResult,
    build_controller,
    experiment_setup,
    safety_layer,
)
from .sensing_worker import FrameClusters, SensingWorker

__all__ = [
    "RemoteDriver",
    "RemoteExperimentResult",
    "SlackGate",
    "StartMoveError",
    "WorkerSensing",
    "move_to",
    "run_remote_experiment",
    "warm_up",
]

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


class _Command(NamedTuple):
    u: np.ndarray


class _Clock:
    """A reference that is the loop time t (the runner samples the scenario's own)."""

    def sample(self, t: float) -> float:
        return t


class _JointMove:
    """u = clip(k (θ* − θ), ±u_max · ratio): a joint-space move for :func:`run_remote_loop`."""

    def __init__(self, target: np.ndarray, vmax: np.ndarray, gain: float, ratio: float) -> None:
        self.target, self.limit, self.gain = target, vmax * ratio, gain

    def step(self, state: RobotState, reference: Any, **_: Any) -> _Command:
        return _Command(np.clip(self.gain * (self.target - state.q), -self.limit, self.limit))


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

    run_remote_loop(remote, move, _Clock(), timeout_s, rate_hz, on_cycle=reached, realtime=True)
    if err[0] > tolerance:
        raise StartMoveError(
            f"the robot at {remote.url} is still {err[0]:.3g} rad from the start configuration "
            f"after {timeout_s} s (tolerance {tolerance} rad)"
        )
    return err[0]


class _ObstacleFeed:
    """Frames from the worker → complete obstacle sets, one octree built per :meth:`work`;
    a complete set is put in use by :meth:`release` at ``stamp + budget_s`` (or at once when
    it is complete later than that)."""

    def __init__(self, worker: SensingWorker, budget_s: float = 0.0) -> None:
        self.worker = worker
        self.budget_s = float(budget_s)
        self.current: list[Obstacle] = []
        self.current_stamp = -np.inf
        self.sets: list[list[Obstacle]] = [[]]
        """Every obstacle set used, in order (index 0: none yet)."""
        self.latency: list[float] = []
        self.build_s: list[float] = []
        self.render_ms: list[float] = []
        self.process_ms: list[float] = []
        self.dropped = 0
        self.ages: list[tuple[float, ...]] = []
        """Per frame used: (stamp, picked up, rendered, processed, sent, received, taken,
        complete, in use), ``time.perf_counter()`` times except the stamp (loop time) [s]."""
        self.t0 = np.inf
        """The loop's time origin on ``time.perf_counter()`` (estimated: min of perf − t)."""
        self._frame: FrameClusters | None = None
        self._taken = np.nan
        self._built: list[Obstacle] = []
        self._ready: tuple[FrameClusters, list[Obstacle], float, float] | None = None

    def work(self, t: float) -> None:
        """Pick up a newer frame; build one octree of the pending one; ready when complete."""
        now = time.perf_counter()
        self.t0 = min(self.t0, now - t)
        new = self.worker.latest()
        if new is not None:
            newest = self.current_stamp if self._ready is None else self._ready[0].stamp
            if new.stamp <= newest:
                self.dropped += 1
            else:
                if self._frame is not None:
                    self.dropped += 1  # superseded before it was complete
                self._frame, self._built = new, []
                self.render_ms.append(new.render_ms)
                self.process_ms.append(new.process_ms)
                self._taken = now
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
            if self._ready is not None:
                self.dropped += 1  # a newer set was complete before the older one was due
            self._ready = (f, self._built, self._taken, time.perf_counter())
            self._frame, self._built = None, []
            self.release(t)

    def release(self, t: float) -> bool:
        """Put the complete set in use when t ≥ its stamp + ``budget_s``; True if it was."""
        r = self._ready
        if r is None or t + 1e-12 < r[0].stamp + self.budget_s:
            return False
        f, built, taken, complete = r
        self.current, self.current_stamp, self._ready = built, f.stamp, None
        self.sets.append(built)
        self.latency.append(t - f.stamp)
        rendered = f.picked_up + 1e-3 * f.render_ms
        self.ages.append((f.stamp, f.picked_up, rendered, rendered + 1e-3 * f.process_ms,
                          f.sent, f.received, taken, complete, time.perf_counter()))  # fmt: skip
        return True


_AGE_STAGES = (
    "pickup", "render", "perception", "send", "receive", "take", "octrees", "hold",
)  # fmt: skip


def frame_age_metrics(ages: list[tuple[float, ...]], t0: float) -> dict[str, float]:
    """Median time of each stage from capture to obstacles in use [ms], and their sum.

    Stages: capture → the worker takes the sample (``pickup``), ``render``, ``perception``,
    pickling and sending (``send``), → received by the control process (``receive``), →
    taken by the loop (``take``), → every octree built (``octrees``), → in use (``hold``:
    the wait for the latency budget).
    """
    if not ages:
        return {}
    a = np.asarray(ages, dtype=float)
    times = np.column_stack((a[:, 0] + t0, a[:, 1:]))
    out = {
        f"frame_age_{name}_median_ms": float(np.median(np.diff(times, axis=1)[:, i]) * 1e3)
        for i, name in enumerate(_AGE_STAGES)
    }
    total = (times[:, -1] - times[:, 0]) * 1e3
    out["frame_age_median_ms"] = float(np.median(total))
    out["frame_age_p90_ms"] = float(np.percentile(total, 90))
    return out


def _median(x: Any) -> float:
    a = np.asarray(x, dtype=float)
    return float(np.median(a)) if a.size else float("nan")


BUILD_SLACK_S = 1e-3
"""Perception work (frame pick-up, one octree ≈ 1 ms) runs in a cycle only with more than
this much of the period left [s] ..."""

BUILD_EVERY = 5
"""... or when the last ``BUILD_EVERY - 1`` cycles had no chance, so that a busy loop still
gets its obstacles (≈ 1 ms late in one cycle of five)."""


class SlackGate:
    """``gate()`` → True when this cycle may do perception work (see :data:`BUILD_SLACK_S`).

    Args:
        slack: ``() -> float``, the time left in the current cycle [s].
        min_slack_s: Work only with more than this left [s].
        every: ... or at least every ``every``-th call.
    """

    def __init__(
        self, slack: Any, min_slack_s: float = BUILD_SLACK_S, every: int = BUILD_EVERY
    ) -> None:
        self.slack, self.min_slack_s, self.every = slack, float(min_slack_s), int(every)
        self._waited = 0
        self.deferred = 0
        """Calls that returned False (cycles without enough slack)."""

    def __call__(self) -> bool:
        if self.slack() > self.min_slack_s or self._waited >= self.every - 1:
            self._waited = 0
            return True
        self._waited += 1
        self.deferred += 1
        return False


class WorkerSensing:
    """The sensing strategy of a remote run: the :class:`SensingWorker` process and the feed.

    ``poll`` pushes (t, θ) into the worker's ring and returns the newest *complete* obstacle
    set once (a :class:`~hrica.runner.Frame` stamped with its capture time); ``idle`` picks
    up frames and builds at most one octree, only in the cycle's slack (:class:`SlackGate`
    on ``slack()``, the time left in the cycle [s]; None: every cycle).
    """

    def __init__(self, config: ExperimentConfig, nq: int, nice: int = 0, slack: Any = None) -> None:
        self.worker = SensingWorker(config, nq, nice=nice)
        self.feed = _ObstacleFeed(self.worker, config.perception_latency_s)
        self._given = 0
        self.gate = SlackGate(slack) if slack is not None else None

    def poll(self, t: float, q: np.ndarray) -> list[Frame]:
        self.worker.push(t, q)
        feed = self.feed
        feed.release(t)
        if len(feed.sets) - 1 > self._given:
            self._given = len(feed.sets) - 1
            return [Frame(float(feed.current_stamp), feed.current)]
        return []

    def idle(self, t: float) -> None:
        if self.gate is None or self.gate():
            self.feed.work(t)

    def metrics(self) -> dict[str, float | int]:
        feed = self.feed
        latency = np.asarray(feed.latency)
        return {
            "perception_frames": len(feed.process_ms),
            "perception_frames_used": len(latency),
            "perception_frames_dropped": int(feed.dropped),
            "perception_time_median_ms": _median(feed.process_ms),
            "render_time_median_ms": _median(feed.render_ms),
            "perception_latency_median_ms": _median(latency * 1e3),
            "perception_latency_p99_ms": (
                float(np.percentile(latency, 99) * 1e3) if latency.size else float("nan")
            ),
            "octree_build_median_ms": _median(np.asarray(feed.build_s) * 1e3),
            "perception_late_frames": int(np.sum(latency > feed.budget_s + 2e-3)),
            "perception_deferred_cycles": int(self.gate.deferred) if self.gate else 0,
            **frame_age_metrics(feed.ages, feed.t0),
        }

    def close(self) -> None:
        self.worker.close()


class _LoopStep:
    """:func:`~hrica.rr.run_remote_loop`'s controller: one cycle of the runner's loop."""

    def __init__(self, loop: Any) -> None:
        self.loop, self.k = loop, 0

    def step(self, state: RobotState, t: float, **_: Any) -> _Command:
        u = self.loop.command(self.k, t, state.q)
        self.k += 1
        return _Command(u)


class RemoteDriver:
    """The robot strategy of a remote run: a Robot Raconteur robot on the wall clock.

    ``drive`` connects (:class:`~hrica.rr.RemoteRobot`), moves to θ(0) (:func:`move_to`) and
    runs the scenario's cycles with :func:`~hrica.rr.run_remote_loop` (absolute deadlines).
    """

    realtime = True

    def __init__(self, url: str, robot: Any, **connect: Any) -> None:
        self.url, self.robot, self.connect = url, robot, connect
        self.stats: Any = None
        self.incidents: list[Any] = []
        """The loop's incidents (``state_gap`` holds, ``service_lost``), in order."""
        self._deadline = float("inf")

    def slack(self) -> float:
        """Time left in the current cycle [s] (``inf`` outside the loop)."""
        return self._deadline - time.perf_counter()

    def _sent(self, loop: Any, cycle: Any) -> bool:
        self._deadline = cycle.deadline
        try:
            return loop.sent(cycle.k, cycle.t)
        finally:
            self._deadline = float("inf")

    def drive(self, scenario: Any, loop: Any) -> dict[str, float | int]:
        from ..rr import RemoteRobot, run_remote_loop

        rate = scenario.control_rate_hz
        with RemoteRobot(self.url, self.robot, **self.connect) as remote:
            move_to(remote, scenario.q0, rate_hz=rate)
            stats = run_remote_loop(
                remote, _LoopStep(loop), _Clock(), scenario.duration_s, rate,
                on_cycle=lambda c: self._sent(loop, c), realtime=True, safety_log=self,
            )  # fmt: skip
        self.stats = stats
        return {
            "loop_cycles": int(stats.cycles),
            "loop_overruns": int(stats.overruns),
            "loop_work_median_us": float(stats.work_median_us),
            "loop_work_p99_us": float(stats.work_p99_us),
            "loop_holds": int(stats.holds),
            "loop_hold_cycles": int(stats.hold_cycles),
            "longest_state_gap_ms": 1e3 * float(stats.longest_gap_s),
            "loop_incidents": len(stats.incidents),
        }


def warm_up(config: ExperimentConfig, robot: Any, scenario: Any) -> None:
    """One cycle with a sensed obstacle through a throwaway controller, before the loop.

    The first cycle that sees an obstacle otherwise loads (or compiles) the compiled kernels
    of the distance and field computations — several seconds on the loaded 2-core machine,
    with the GIL held, *inside* the real-time loop: measured, a 5.6 s stall that raised
    ``ServiceLostError`` and one of 10.7 s (Robot Raconteur's threads, needing the GIL, could
    not deliver states either). The throwaway controller (and safety layer) has the run's
    settings, so the same code paths are warmed, and the run's own are untouched.
    """
    controller = build_controller(config, robot)
    layer = safety_layer(config, controller)
    state = RobotState(robot, scenario.q0)
    # a 10 cm cube of points 0.25 m beside the tool, coming at it at 1 m/s: inside η_lim and
    # d_i, so every term is active (the SSM's directional QP, the evasion dampers)
    grid = np.linspace(-0.05, 0.05, 6)
    cube = np.stack(np.meshgrid(grid, grid, grid), axis=-1).reshape(-1, 3)
    obstacle = Obstacle.from_points(
        state.ee_position + np.array([0.25, 0.0, 0.0]) + cube, 0.02,
        velocity=np.array([-1.0, 0.0, 0.0]), label="warm-up", stamp=0.0,
    )  # fmt: skip
    reference = scenario.reference.sample(0.0)
    if layer is not None:
        if layer.watchdog is not None:
            layer.watchdog.observe(0.0)  # a fresh frame: the nominal path (SSM, dampers)
        layer.step(state, reference, [obstacle], 0.0, q=scenario.q0)
        layer.step(state, reference, [obstacle], 1.0, q=scenario.q0)  # stale: the stop path
    elif config.avoidance:
        controller.step(state, reference, [obstacle])
    else:
        controller.step(state, reference)
        controller.field.calculator(state).compute(state, [obstacle])


class _RemoteSafetyLog(SafetyLogObserver):
    """The per-cycle safety log of a remote run, with the loop's incidents beside the layer's.

    The Robot Raconteur incidents (``state_gap``: late states ridden through with u = 0;
    ``service_lost``: the halt) are on the loop's clock, like the records, and are merged
    with the safety layer's in time order. The file is written at the end of the run *and*
    when the run ends with an error (:meth:`write`), so a lost service leaves its log.
    """

    def __init__(self, nq: int, links: list[str], path: Any, driver: RemoteDriver) -> None:
        super().__init__(nq, links, path)
        self.driver = driver

    def write(self, layer: Any) -> None:
        incidents = list(layer.incidents) if layer is not None else []
        incidents += self.driver.incidents
        self.log.incidents = sorted(incidents, key=lambda i: i.t)
        if self.path is not None:
            self.log.save(self.path)

    def finish(self, result: Any) -> None:
        self.write(result.layer)
        result.metrics["safety_log_records"] = self.log.count


def run_remote_experiment(
    config: ExperimentConfig,
    url: str,
    progress: bool | None = None,
    *,
    username: str | None = None,
    password: str | None = None,
    loss_timeout: float = 0.5,
    connect_timeout: float = 5.0,
    worker_nice: int = 0,
    safety_log: str | Path | None = None,
) -> RemoteExperimentResult:
    """Run Experiment ``config.number`` in real time on the robot at ``url``.

    Args:
        config: The settings (``perception_latency_s`` is the latency budget: a frame is
            used no earlier than its capture time plus this, as in a local run; later when the
            real pipeline is slower, counted in ``perception_late_frames``).
        url: Robot Raconteur URL of a robot implementing
            ``com.robotraconteur.robotics.robot.Robot``.
        progress: Draw a progress bar (default: when stderr is a terminal).
        username, password: Credentials of an authenticated service (default: the
            environment variables ``HRICA_RR_USERNAME`` / ``HRICA_RR_PASSWORD``).
        loss_timeout: No new robot state for this long [s] counts as a lost service.
        connect_timeout: Longest wait to connect [s].
        worker_nice: Priority decrement of the perception process (measured under load:
            10 starved it to 2–3 frames/s with no gain in loop rate, so 0).
        safety_log: Write the per-cycle safety log (:class:`~hrica.safety.SafetyLog`) there,
            with the Robot Raconteur incidents (``state_gap``, ``service_lost``) beside the
            safety layer's; written also when the run ends with an error.

    Raises:
        InvalidParameterError: a bad configuration.
        RobotConnectionError, RobotAuthenticationError, RobotMismatchError: connecting.
        ServiceLostError, RobotFaultError: the robot went away or faulted during the run.
        StartMoveError: the robot did not reach θ(0).
        SensingWorkerError: the perception process failed.
    """
    setup = experiment_setup(config)
    robot, scenario = setup.robot, setup.scenario
    driver = RemoteDriver(
        url,
        robot,
        username=username if username is not None else os.environ.get(USERNAME_ENV),
        password=password if password is not None else os.environ.get(PASSWORD_ENV),
        loss_timeout=loss_timeout,
        connect_timeout=connect_timeout,
    )
    sensing = (
        WorkerSensing(config, robot.nq, nice=worker_nice, slack=driver.slack)
        if config.human
        else None
    )
    bar = ProgressObserver(scenario.cycles + 16, f"experiment {config.number} @ {url}", progress)
    log = None
    if safety_log is not None:
        log = _RemoteSafetyLog(robot.nq, setup.link_names(), safety_log, driver)
    warm_up(config, robot, scenario)
    try:
        res = setup.run(sensing, [bar] if log is None else [bar, log], robot=driver)
    except BaseException:
        if log is not None:
            log.write(setup.layer)  # the records and incidents up to the failure
        raise
    finally:
        if sensing is not None:
            sensing.close()
    if res.log.t.size == 0:
        raise HricaError(f"the run against {url} completed no control cycle")
    stats = driver.stats
    latency = np.asarray(sensing.feed.latency) if sensing is not None else np.zeros(0)
    return setup.result(res, RemoteExperimentResult, robot_url=url,
                        loop_rate_hz=stats.loop_rate_hz, overrun_fraction=stats.overrun_fraction,
                        perception_latency_s=latency)  # fmt: skip

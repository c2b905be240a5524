r"""The fixed-rate control loop against a remote robot (the paper's 500 Hz PC loop)."""

from __future__ import annotations

import gc
import time
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

import numpy as np

from .._realtime import control_cpu, freeze_gc, promote, sleep_until
from .._validation import positive
from ..references.sample import ReferenceSample
from ..safety import Incident
from ..state import RobotState
from .errors import RemoteRobotError, ServiceLostError
from .remote_robot import RemoteRobot, RemoteState

__all__ = ["CLIENT_PRIORITY", "RemoteCycle", "RemoteLoopStats", "run_remote_loop"]

CLIENT_PRIORITY = 40
"""Real-time priority of the control loop's threads with ``realtime=True`` (the simulated
robot's are above, at 45)."""


class _Controller(Protocol):
    def step(self, state: RobotState, reference: ReferenceSample, **kwargs: Any) -> Any: ...


class _Reference(Protocol):
    def sample(self, t: float) -> ReferenceSample: ...


class RemoteCycle(NamedTuple):
    """What one cycle of :func:`run_remote_loop` did, passed to ``on_cycle``.

    Attributes:
        k: Index of this controller cycle (0, 1, ...; hold cycles are not counted, so it
            indexes a log written from ``on_cycle`` without gaps).
        t: Loop time at the start of the cycle [s] (the reference is sampled at t).
        state: The robot state read, ``(q, qdot, seqno, stamp)``.
        robot_state: The :class:`hrica.RobotState`, updated at ``state.q``.
        result: The controller's result (``result.u`` was sent).
        deadline: ``time.perf_counter()`` at which this cycle's period ends [s] (work done in
            ``on_cycle`` after it is an overrun).
    """

    k: int
    t: float
    state: RemoteState
    robot_state: RobotState
    result: Any
    deadline: float = float("nan")


class RemoteLoopStats(NamedTuple):
    """Timing and outcome of :func:`run_remote_loop`.

    Attributes:
        cycles: Cycles run (hold cycles included).
        elapsed_s: Wall time of the loop [s].
        loop_rate_hz: cycles / elapsed_s [Hz].
        overruns: Cycles whose work ended after the cycle's deadline.
        overrun_fraction: overruns / cycles.
        work_median_us: Median time of read → compute → send [µs].
        work_p99_us: 99th percentile of that time [µs].
        last: The controller's result of the last cycle (None if no cycle ran).
        stopped_by_callback: ``on_cycle`` returned False.
        holds: Times the states were late and the loop held the robot (u = 0).
        hold_cycles: Cycles spent holding.
        longest_gap_s: Longest time without a new robot state [s].
        state_gaps: Histogram of the time between new states (:class:`~hrica.rr.GapHistogram`
            as a dict).
        incidents: One :class:`hrica.safety.Incident` per hold (kind ``"state_gap"``).
        gc_full_collections: Generation-2 garbage collections during the loop.
        gc_longest_pause_ms: Longest garbage collection during the loop [ms].
        scheduling: The scheduling the loop ran with (``"SCHED_FIFO 40 on CPU 1"``, ``"normal"``).
    """

    cycles: int
    elapsed_s: float
    loop_rate_hz: float
    overruns: int
    overrun_fraction: float
    work_median_us: float
    work_p99_us: float
    last: Any
    stopped_by_callback: bool
    holds: int = 0
    hold_cycles: int = 0
    longest_gap_s: float = 0.0
    state_gaps: dict | None = None
    incidents: tuple[Incident, ...] = ()
    gc_full_collections: int = 0
    gc_longest_pause_ms: float = 0.0
    scheduling: str = "normal"


class _GcWatch:
    """Counts full collections and the longest pause while installed (``gc.callbacks``)."""

    def __init__(self) -> None:
        self.full = 0
        self.longest_s = 0.0
        self._t = 0.0

    def __call__(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._t = time.perf_counter()
            return
        pause = time.perf_counter() - self._t
        if pause > self.longest_s:
            self.longest_s = pause
        if info.get("generation") == 2:
            self.full += 1


class _Holds:
    """Late states → zero velocity, held until a fresh state; each hold is an incident."""

    def __init__(self, remote: RemoteRobot, safety_log: Any) -> None:
        self.remote = remote
        self.incidents: list[Incident] = []
        self._log = getattr(safety_log, "incidents", None)
        self.since: float | None = None
        self.count = 0
        self.cycles = 0
        self._cycles_now = 0

    def add(self, incident: Incident) -> None:
        self.incidents.append(incident)
        if self._log is not None:
            self._log.append(incident)

    def hold(self, t: float, state: RemoteState) -> None:
        if self.since is None:
            self.since = t - state.age_s
            self.count += 1
            self._cycles_now = 0
        self.remote.send_velocity(np.zeros(self.remote.n))
        self.cycles += 1
        self._cycles_now += 1

    def resume(self, t: float) -> None:
        gap = self.remote.last_gap_s
        self.add(
            Incident(
                float(self.since),
                "state_gap",
                f"no new robot_state for {1e3 * gap:.1f} ms: commanded zero velocity and held "
                f"for {self._cycles_now} cycles, resumed at t = {t:.3f} s",
            )
        )
        self.since = None


def run_remote_loop(
    remote: RemoteRobot,
    controller: _Controller,
    reference: _Reference,
    duration_s: float,
    rate_hz: float = 500.0,
    on_cycle: Callable[[RemoteCycle], bool | None] | None = None,
    step_kwargs: Callable[[float, RobotState], dict[str, Any]] | None = None,
    *,
    state_timeout: float = 0.010,
    safety_log: Any = None,
    realtime: bool = False,
    gc_freeze: bool = True,
) -> RemoteLoopStats:
    r"""Each cycle: θ ← ``read_state``, ``state.update(θ)``, u ← ``controller.step``, send u.

    Cycles start every 1/``rate_hz`` s on absolute deadlines. A cycle that ends after its
    deadline is an overrun; the next one starts at once, and after more than a full period of
    delay the schedule re-anchors instead of bursting to catch up. At the end a zero velocity
    is sent (the robot stays in velocity mode); on any exception, including
    ``KeyboardInterrupt`` and :class:`~hrica.rr.ServiceLostError`, the robot is halted (best
    effort) and the exception propagates.

    **Late states: ride through.** When the newest state is older than ``state_timeout``
    (the robot is no longer where the controller thinks), the cycle sends u = 0 instead of
    stepping the controller, and keeps doing so until a new state arrives; then the loop
    resumes (the reference at the current t). Each such hold is an incident
    (``kind="state_gap"``, with the length of the gap) in :attr:`RemoteLoopStats.incidents`
    and, when given, in ``safety_log.incidents``. Only a gap longer than the robot's
    ``loss_timeout`` (:class:`~hrica.rr.RemoteRobot`, default 0.5 s) or a closed connection
    halts the run, with :class:`~hrica.rr.ServiceLostError` naming the longest gap (an
    incident of kind ``"service_lost"``). The robot keeps its own command timeout (20 ms for
    ``serve-sim``): it stops by itself if even the zero commands stop arriving.
    ``on_cycle`` and ``step_kwargs`` are called on controller cycles only, not while holding.

    Args:
        remote: The connected robot.
        controller: Anything with ``step(state, reference_sample, **kwargs)`` returning a
            result with ``u`` (e.g. :class:`hrica.control.KinematicController`).
        reference: Anything with ``sample(t)`` (e.g. :class:`hrica.references.ConstantPose`).
        duration_s: Loop duration [s].
        rate_hz: Loop rate [Hz] (the paper's 500 Hz).
        on_cycle: Called after each cycle's command is sent; returning False stops the loop.
        step_kwargs: ``(t, state) -> dict`` of extra keyword arguments of ``controller.step``
            (e.g. ``sigma`` and ``f_r`` from the obstacles).
        state_timeout: A state older than this [s] is late: hold (u = 0). Default 10 ms, five
            periods of a 500 Hz robot.
        safety_log: Anything with an ``incidents`` list (:class:`hrica.safety.SafetyLog`).
        realtime: Run this process's threads in the real-time class on the control CPU while
            the loop runs, where the OS permits it (:func:`hrica._realtime.promote`; the
            outcome is in :attr:`RemoteLoopStats.scheduling`).
        gc_freeze: Exclude the objects alive at the start from garbage collection during the
            loop (``gc.freeze``; a full collection otherwise stalls the loop 40–150 ms).
    """
    duration_s = positive(duration_s, "duration_s", allow_zero=True)
    period = 1.0 / positive(rate_hz, "rate_hz")
    state_timeout = positive(state_timeout, "state_timeout")
    state = RobotState(remote.robot)
    work: list[float] = []
    overruns = 0
    last = None
    stopped = False
    k = 0
    holds = _Holds(remote, safety_log)
    watch = _GcWatch()
    promotion = None
    scheduling = "normal"
    if realtime:  # first: the collection below, and Robot Raconteur's threads, then run
        # at real-time priority (measured at load 11-13: a collection at normal priority,
        # beside a busy perception process, left the first read 508 ms "without a state")
        promotion = promote(CLIENT_PRIORITY, control_cpu())
        scheduling = promotion.policy
        if promotion.cpus is not None:
            scheduling += f" on CPUs {sorted(promotion.cpus)}"
    if gc_freeze:
        freeze_gc()
    gc.callbacks.append(watch)
    t = 0.0
    t0 = deadline = time.perf_counter()
    try:
        remote.wait_for_new_state()  # the set-up above is no gap of the robot's
        remote.reset_gaps()
        t0 = deadline = time.perf_counter()
        while True:
            start = time.perf_counter()
            t = start - t0
            if t >= duration_s:
                break
            s = remote.read_state()
            if s.age_s > state_timeout:
                holds.hold(t, s)
            else:
                if holds.since is not None:
                    holds.resume(t)
                state.update(s.q)
                kwargs = step_kwargs(t, state) if step_kwargs is not None else {}
                last = controller.step(state, reference.sample(t), **kwargs)
                remote.send_velocity(last.u)
                cycle = RemoteCycle(k - holds.cycles, t, s, state, last, deadline + period)
                if on_cycle is not None and on_cycle(cycle) is False:
                    stopped = True
                    k += 1
                    break
            end = time.perf_counter()
            work.append(end - start)
            k += 1
            deadline += period
            delay = deadline - end
            if delay > 0:
                sleep_until(deadline)
            else:
                overruns += 1
                if delay < -period:
                    deadline = end
        elapsed = time.perf_counter() - t0
        if k:
            remote.read_state()
            remote.send_velocity(np.zeros(remote.n))
    except BaseException as exc:
        if isinstance(exc, ServiceLostError):
            holds.add(Incident(float(t), "service_lost", str(exc)))
        try:
            remote.halt()
        except RemoteRobotError:
            pass
        raise
    finally:
        gc.callbacks.remove(watch)
        if promotion is not None:
            promotion.restore()
        if gc_freeze:
            gc.unfreeze()
    w = np.asarray(work) * 1e6
    return RemoteLoopStats(
        cycles=k,
        elapsed_s=elapsed,
        loop_rate_hz=k / elapsed if elapsed > 0 else 0.0,
        overruns=overruns,
        overrun_fraction=overruns / k if k else 0.0,
        work_median_us=float(np.median(w)) if w.size else float("nan"),
        work_p99_us=float(np.percentile(w, 99)) if w.size else float("nan"),
        last=last,
        stopped_by_callback=stopped,
        holds=holds.count,
        hold_cycles=holds.cycles,
        longest_gap_s=float(remote.state_gaps.longest_s),
        state_gaps=remote.state_gaps.as_dict(),
        incidents=tuple(holds.incidents),
        gc_full_collections=watch.full,
        gc_longest_pause_ms=1e3 * watch.longest_s,
        scheduling=scheduling,
    )

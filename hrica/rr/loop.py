r"""The fixed-rate control loop against a remote robot (the paper's 500 Hz PC loop)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

import numpy as np

from .._validation import positive
from ..references.sample import ReferenceSample
from ..state import RobotState
from .errors import RemoteRobotError
from .remote_robot import RemoteRobot, RemoteState

__all__ = ["RemoteCycle", "RemoteLoopStats", "run_remote_loop"]


class _Controller(Protocol):
    def step(self, state: RobotState, reference: ReferenceSample, **kwargs: Any) -> Any: ...


class _Reference(Protocol):
    def sample(self, t: float) -> ReferenceSample: ...


class RemoteCycle(NamedTuple):
    """What one cycle of :func:`run_remote_loop` did, passed to ``on_cycle``.

    Attributes:
        k: Cycle index (0, 1, ...).
        t: Loop time at the start of the cycle [s] (the reference is sampled at t).
        state: The robot state read, ``(q, qdot, seqno, stamp)``.
        robot_state: The :class:`hrica.RobotState`, updated at ``state.q``.
        result: The controller's result (``result.u`` was sent).
    """

    k: int
    t: float
    state: RemoteState
    robot_state: RobotState
    result: Any


class RemoteLoopStats(NamedTuple):
    """Timing and outcome of :func:`run_remote_loop`.

    Attributes:
        cycles: Cycles run.
        elapsed_s: Wall time of the loop [s].
        loop_rate_hz: cycles / elapsed_s [Hz].
        overruns: Cycles whose work ended after the cycle's deadline.
        overrun_fraction: overruns / cycles.
        work_median_us: Median time of read → compute → send [µs].
        work_p99_us: 99th percentile of that time [µs].
        last: The controller's result of the last cycle (None if no cycle ran).
        stopped_by_callback: ``on_cycle`` returned False.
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


def run_remote_loop(
    remote: RemoteRobot,
    controller: _Controller,
    reference: _Reference,
    duration_s: float,
    rate_hz: float = 500.0,
    on_cycle: Callable[[RemoteCycle], bool | None] | None = None,
    step_kwargs: Callable[[float, RobotState], dict[str, Any]] | None = None,
) -> RemoteLoopStats:
    r"""Each cycle: θ ← ``read_state``, ``state.update(θ)``, u ← ``controller.step``, send u.

    Cycles start every 1/``rate_hz`` s on absolute deadlines. A cycle that ends after its
    deadline is an overrun; the next one starts at once, and after more than a full period of
    delay the schedule re-anchors instead of bursting to catch up. At the end a zero velocity
    is sent (the robot stays in velocity mode); on any exception, including
    ``KeyboardInterrupt`` and :class:`~hrica.rr.ServiceLostError`, the robot is halted (best
    effort) and the exception propagates.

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
    """
    duration_s = positive(duration_s, "duration_s", allow_zero=True)
    period = 1.0 / positive(rate_hz, "rate_hz")
    state = RobotState(remote.robot)
    work: list[float] = []
    overruns = 0
    last = None
    stopped = False
    k = 0
    t0 = time.perf_counter()
    deadline = t0
    try:
        while True:
            start = time.perf_counter()
            t = start - t0
            if t >= duration_s:
                break
            s = remote.read_state()
            state.update(s.q)
            kwargs = step_kwargs(t, state) if step_kwargs is not None else {}
            last = controller.step(state, reference.sample(t), **kwargs)
            remote.send_velocity(last.u)
            if on_cycle is not None and on_cycle(RemoteCycle(k, t, s, state, last)) is False:
                stopped = True
                k += 1
                break
            end = time.perf_counter()
            work.append(end - start)
            k += 1
            deadline += period
            delay = deadline - end
            if delay > 0:
                time.sleep(delay)
            else:
                overruns += 1
                if delay < -period:
                    deadline = end
        elapsed = time.perf_counter() - t0
        if k:
            remote.read_state()
            remote.send_velocity(np.zeros(remote.n))
    except BaseException:
        try:
            remote.halt()
        except RemoteRobotError:
            pass
        raise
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
    )

r"""``hrica bench rr``: the Robot Raconteur seam on loopback, timed.

The simulated DIA10 (``serve-sim``) runs in a child process; this process is the controller.

- **Round trip**: state read → command written → the command visible in a later state
  (the service echoes the u it applied in ``joint_velocity_command``). Each probe reads a
  state, writes a uniquely tagged u and polls the state until the tag comes back; probes start
  at a random phase of the service's period, so the figure includes the wait for the next
  service tick (uniform in [0, Δt], 1 ms on average) as a real controller's would.

  What it consists of (both processes time-stamped on the same monotonic clock, 600 probes,
  load 4–5, issue #16), median per part, before → after the fixes:

  ===========================================  =========  =======
  read the state (client)                         318 µs    35 µs
  write the command (client, pack + send)         213 µs   124 µs
  command on the wire → in the robot's hands      247 µs   200 µs
  wait for the robot's next tick (the phase)      629 µs   806 µs
  the tick (integrate, state, publish)            513 µs   285 µs
  state on the wire → seen by the client       not timed   350 µs
  total (``hrica bench rr`` median, load 3–5)    2.55 ms  2.03 ms
  ===========================================  =========  =======

  The causes removed: Robot Raconteur's wire converted all 500 states/s on its own threads
  with the GIL held (:mod:`hrica.rr.wire`), delaying the client's reads and the delivery of
  states; the robot built a new ``RobotState`` structure per tick (90 µs) and checked each
  command at every tick instead of once on arrival. What remains is the phase (inherent to a
  robot on its own clock), Robot Raconteur's synchronous send (the sending thread waits for
  its I/O thread) and the conversion of one state per cycle.
- **Loop**: :func:`hrica.rr.run_remote_loop` with the kinematic controller regulating to a
  pose 7 cm away, at ``rate_hz`` for ``duration_s``: achieved rate and overrun fraction.
- **Baseline, same run**: ``state.update`` + ``controller.step`` in-process, so the RR
  overhead per cycle is ``cycle_work_median_us - local_step_median_us``.
- **Gaps, both sides**: the histogram of the time between new states as the loop saw them,
  and of the time between ticks of the service's clock with its late-tick count (read from
  ``serve-sim`` when it exits); holds (late states ridden through with u = 0), full garbage
  collections in the loop, and the scheduling each side ran with.
- **A busy PC**: ``load=N`` runs N CPU-bound processes (``while True: pass``, normal
  priority) beside the loop for the whole run; ``with_operator=True`` also runs the remote
  experiment's perception process (operator, synthetic Kinect, perception at 30 Hz, fed
  with the loop's (t, θ)), as a normal process (see :mod:`hrica.experiments.sensing_worker`).

The targets (issue #16): loop ≥ 495 Hz, overruns ≤ 1 %, round trip p99 ≤ 5 ms, no abort
(``targets_met``). Run with ``OPENBLAS_NUM_THREADS=1``; the figures depend on the machine's
load, which the figures of a loaded run are about.
"""

from __future__ import annotations

import subprocess
import sys
import time
from typing import Any

import numpy as np

from .._realtime import control_cpu, freeze_gc, promote
from ..control import KinematicController
from ..references import ConstantPose
from ..robots.registry import load_robot
from ..state import RobotState
from ._timing import time_calls

__all__ = ["format_rr_table", "run_rr_bench"]


def _local_step_us(robot: Any, controller: KinematicController, reference: Any, n: int) -> float:
    state = RobotState(robot)
    sample = reference.sample(0.0)

    def step() -> None:
        state.update(robot.q_home)
        controller.step(state, sample)

    return float(np.median(time_calls(step, n, warmup=0)) * 1e6)


def _roundtrips(remote: Any, n: int, period: float, seed: int) -> tuple[np.ndarray, int]:
    rng = np.random.default_rng(seed)
    u = np.zeros(remote.n)
    out, lost = [], 0
    for k in range(n):
        time.sleep(rng.uniform(0.0, period))
        u[0] = 1e-6 * (1 + k % 997) * (-1) ** k  # a unique, harmless tag [rad/s]
        t0 = time.perf_counter()
        remote.read_state()
        remote.send_velocity(u)
        deadline = t0 + 0.05
        while True:
            remote.read_state()
            now = time.perf_counter()
            if remote.applied_command.shape == u.shape and remote.applied_command[0] == u[0]:
                out.append(now - t0)
                break
            if now > deadline:
                lost += 1
                break
            time.sleep(50e-6)
    remote.send_velocity(np.zeros(remote.n))
    return np.asarray(out) * 1e6, lost


def _start_load(n: int) -> list[subprocess.Popen]:
    """N CPU-bound child processes at normal priority (stopped by :func:`_stop_load`)."""
    procs: list[subprocess.Popen] = []
    try:
        for _ in range(n):
            procs.append(
                subprocess.Popen(
                    [sys.executable, "-c", "while True: pass"],
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
    except BaseException:
        _stop_load(procs)
        raise
    return procs


def _stop_load(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        p.kill()
    for p in procs:
        p.wait(timeout=10)


class _Operator:
    """The remote experiment's perception process beside the loop, fed every cycle."""

    def __init__(self, robot: Any, duration_s: float) -> None:
        from ..experiments import ExperimentConfig
        from ..experiments.sensing_worker import SensingWorker

        config = ExperimentConfig(1, robot=robot.name, duration_s=max(duration_s, 1.0))
        self.worker = SensingWorker(config, robot.nq)
        self.frames = 0
        self.render_ms: list[float] = []
        self.process_ms: list[float] = []

    def push(self, t: float, state: RobotState) -> dict[str, Any]:
        self.worker.push(t, state.q)
        return {}

    def pick_up(self, cycle: Any) -> None:
        frame = self.worker.latest()
        if frame is not None:
            self.frames += 1
            self.render_ms.append(frame.render_ms)
            self.process_ms.append(frame.process_ms)

    def close(self) -> None:
        self.worker.close()


def run_rr_bench(
    duration_s: float = 10.0,
    rate_hz: float = 500.0,
    roundtrip_samples: int = 1000,
    robot_name: str = "dia10_left",
    seed: int = 0,
    *,
    load: int = 0,
    with_operator: bool = False,
    realtime: bool = True,
) -> dict:
    """Measure the round trip and the 500 Hz loop over Robot Raconteur on loopback.

    Args:
        duration_s: Loop duration [s].
        rate_hz: Loop rate [Hz].
        roundtrip_samples: Round-trip probes.
        robot_name: Robot simulated and controlled.
        seed: Seed of the probes' random phases.
        load: CPU-bound processes running beside the loop.
        with_operator: Also run the remote experiment's perception process.
        realtime: Real-time scheduling of the service and of the loop where permitted
            (:mod:`hrica._realtime`); False measures a plain normal-priority pair.

    Returns:
        ``{"rr": {"roundtrip_median_us", "roundtrip_p99_us", "loop_rate_hz",
        "overrun_fraction", "targets_met", ...}}`` (all figures of one run; see the module
        docstring). A run the loop aborted has ``"aborted"`` (the error) and the figures so far.
    """
    from ..rr import RemoteRobot, ServiceLostError, SimServiceProcess, run_remote_loop

    robot = load_robot(robot_name)
    controller = KinematicController(robot, dt=1.0 / rate_hz)
    loaders = _start_load(int(load))
    operator = None
    stats = None
    aborted = None
    try:
        operator = _Operator(robot, duration_s) if with_operator else None
        service = SimServiceProcess(robot_name, realtime=realtime)
        try:
            with RemoteRobot(service.url, robot) as remote:
                q0 = remote.read_state().q
                target = RobotState(robot, q0).ee_position + np.array([0.05, -0.04, 0.03])
                reference = ConstantPose(target)
                local_us = _local_step_us(robot, controller, reference, 500)
                # the loop freezes the collector too; its collection is then short, and the
                # robot's 20 ms command timeout does not fire between the probes and the loop
                freeze_gc()
                promotion = promote(cpus=control_cpu()) if realtime else None
                try:
                    rtt, lost = _roundtrips(remote, roundtrip_samples, 1.0 / 500.0, seed)
                finally:
                    if promotion is not None:
                        promotion.restore()
                try:
                    stats = run_remote_loop(
                        remote,
                        controller,
                        reference,
                        duration_s,
                        rate_hz,
                        on_cycle=operator.pick_up if operator else None,
                        step_kwargs=operator.push if operator else None,
                        realtime=realtime,
                    )
                except ServiceLostError as exc:
                    aborted = str(exc)
        finally:
            service.close()
    finally:
        if operator is not None:
            operator.close()
        _stop_load(loaders)
    svc = service.stats or {}
    out: dict[str, Any] = {
        "roundtrip_median_us": float(np.median(rtt)) if rtt.size else float("nan"),
        "roundtrip_p99_us": float(np.percentile(rtt, 99)) if rtt.size else float("nan"),
        "roundtrip_samples": int(rtt.size),
        "roundtrip_lost": int(lost),
        "target_rate_hz": float(rate_hz),
        "local_step_median_us": local_us,
        "robot": robot_name,
        "service_period_us": 1e6 / 500.0,
        "load_processes": int(load),
        "with_operator": bool(with_operator),
        "perception_frames": operator.frames if operator is not None else 0,
        "perception_scheduling": operator.worker.scheduling if operator is not None else None,
        "perception_render_median_ms": (
            float(np.median(operator.render_ms)) if operator and operator.render_ms else None
        ),
        "perception_process_median_ms": (
            float(np.median(operator.process_ms)) if operator and operator.process_ms else None
        ),
        "aborted": aborted,
        "service_ticks": svc.get("ticks"),
        "service_late_ticks": svc.get("late_ticks"),
        "service_command_timeouts": svc.get("command_timeouts"),
        "service_tick_work_max_ms": svc.get("tick_work_max_ms"),
        "service_tick_gaps": svc.get("tick_gaps"),
        "service_scheduling": svc.get("scheduling"),
    }
    if stats is not None:
        out.update(
            loop_rate_hz=float(stats.loop_rate_hz),
            overrun_fraction=float(stats.overrun_fraction),
            overruns=int(stats.overruns),
            cycles=int(stats.cycles),
            duration_s=float(stats.elapsed_s),
            cycle_work_median_us=float(stats.work_median_us),
            cycle_work_p99_us=float(stats.work_p99_us),
            rr_overhead_median_us=float(stats.work_median_us - local_us),
            final_position_error_m=float(stats.last.position_error_norm)
            if stats.last is not None
            else float("nan"),
            holds=int(stats.holds),
            hold_cycles=int(stats.hold_cycles),
            longest_state_gap_ms=1e3 * float(stats.longest_gap_s),
            state_gaps=stats.state_gaps,
            gc_full_collections=int(stats.gc_full_collections),
            gc_longest_pause_ms=float(stats.gc_longest_pause_ms),
            loop_scheduling=stats.scheduling,
        )
    out["targets_met"] = bool(
        stats is not None
        and aborted is None
        and out["loop_rate_hz"] >= 495.0
        and out["overrun_fraction"] <= 0.01
        and out["roundtrip_p99_us"] <= 5000.0
    )
    return {"rr": out}


def format_rr_table(result: dict) -> str:
    """A plain-text table of :func:`run_rr_bench`'s result."""
    from ..rr import GapHistogram

    r = result["rr"]
    rows = [
        ("round trip median", f"{r['roundtrip_median_us']:.0f} µs"),
        ("round trip p99", f"{r['roundtrip_p99_us']:.0f} µs"),
        ("round-trip probes (lost)", f"{r['roundtrip_samples']} ({r['roundtrip_lost']})"),
    ]
    if r.get("aborted"):
        rows.append(("ABORTED", r["aborted"]))
    if "loop_rate_hz" in r:
        rows += [
            ("loop rate", f"{r['loop_rate_hz']:.1f} Hz of {r['target_rate_hz']:.0f} Hz"),
            ("overrun fraction", f"{100 * r['overrun_fraction']:.2f} % of {r['cycles']} cycles"),
            ("cycle work median", f"{r['cycle_work_median_us']:.0f} µs"),
            ("cycle work p99", f"{r['cycle_work_p99_us']:.0f} µs"),
            ("local step median (baseline)", f"{r['local_step_median_us']:.0f} µs"),
            ("RR overhead per cycle (median)", f"{r['rr_overhead_median_us']:.0f} µs"),
            ("final position error", f"{r['final_position_error_m']:.2e} m"),
            ("holds (late states, u = 0)", f"{r['holds']} ({r['hold_cycles']} cycles)"),
            ("state gaps, loop", GapHistogram.from_dict(r["state_gaps"]).format()),
            ("full GCs in the loop (longest GC)",
             f"{r['gc_full_collections']} ({r['gc_longest_pause_ms']:.1f} ms)"),
            ("loop scheduling", r["loop_scheduling"]),
        ]  # fmt: skip
    if r.get("service_tick_gaps"):
        rows += [
            ("service ticks (late)", f"{r['service_ticks']} ({r['service_late_ticks']})"),
            ("service tick gaps", GapHistogram.from_dict(r["service_tick_gaps"]).format()),
            ("service command timeouts", f"{r['service_command_timeouts']}"),
            ("service scheduling", str(r["service_scheduling"])),
        ]
    busy = f"{r['load_processes']} CPU-bound processes"
    if r["with_operator"]:
        busy += f" + the perception process ({r['perception_frames']} frames)"
        if r.get("perception_render_median_ms") is not None:
            rows.append(
                (
                    "perception frame (median)",
                    f"render {r['perception_render_median_ms']:.1f} ms + perception "
                    f"{r['perception_process_median_ms']:.1f} ms; {r['perception_scheduling']}",
                )
            )
    rows += [
        ("beside the loop", busy),
        ("targets met (≥ 495 Hz, ≤ 1 %, p99 ≤ 5 ms)", "yes" if r["targets_met"] else "NO"),
    ]
    width = max(len(k) for k, _ in rows)
    lines = [f"Robot Raconteur loopback ({r['robot']}, {r.get('duration_s', 0.0):.1f} s)"]
    lines += [f"  {k:<{width}}  {v}" for k, v in rows]
    return "\n".join(lines)

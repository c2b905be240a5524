r"""``hrica bench rr``: the Robot Raconteur seam on loopback, timed.

The simulated DIA10 (``serve-sim``) runs in a child process; this process is the controller.

- **Round trip**: state read → command written → the command visible in a later state
  (the service echoes the u it applied in ``joint_velocity_command``). Each probe reads a
  state, writes a uniquely tagged u and polls the state until the tag comes back; probes start
  at a random phase of the service's period, so the figure includes the wait for the next
  service tick (uniform in [0, Δt]) as a real controller's would.
- **Loop**: :func:`hrica.rr.run_remote_loop` with the kinematic controller regulating to a
  pose 7 cm away, at ``rate_hz`` for ``duration_s``: achieved rate and overrun fraction.
- **Baseline, same run**: ``state.update`` + ``controller.step`` in-process, so the RR
  overhead per cycle is ``cycle_work_median_us - local_step_median_us``.

Run with ``OPENBLAS_NUM_THREADS=1``; the figures depend on the machine's load.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..control import KinematicController
from ..references import ConstantPose
from ..robots.registry import load_robot
from ..state import RobotState

__all__ = ["format_rr_table", "run_rr_bench"]


def _local_step_us(robot: Any, controller: KinematicController, reference: Any, n: int) -> float:
    state = RobotState(robot)
    sample = reference.sample(0.0)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        state.update(robot.q_home)
        controller.step(state, sample)
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e6)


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


def run_rr_bench(
    duration_s: float = 10.0,
    rate_hz: float = 500.0,
    roundtrip_samples: int = 1000,
    robot_name: str = "dia10_left",
    seed: int = 0,
) -> dict:
    """Measure the round trip and the 500 Hz loop over Robot Raconteur on loopback.

    Returns:
        ``{"rr": {"roundtrip_median_us", "roundtrip_p99_us", "loop_rate_hz",
        "overrun_fraction", ...}}`` (all figures of one run; see the module docstring).
    """
    from ..rr import RemoteRobot, SimServiceProcess, run_remote_loop

    robot = load_robot(robot_name)
    controller = KinematicController(robot, dt=1.0 / rate_hz)
    with SimServiceProcess(robot_name) as service, RemoteRobot(service.url, robot) as remote:
        q0 = remote.read_state().q
        reference = ConstantPose(RobotState(robot, q0).ee_position + np.array([0.05, -0.04, 0.03]))
        local_us = _local_step_us(robot, controller, reference, 500)
        rtt, lost = _roundtrips(remote, roundtrip_samples, 1.0 / 500.0, seed)
        stats = run_remote_loop(remote, controller, reference, duration_s, rate_hz)
    return {
        "rr": {
            "roundtrip_median_us": float(np.median(rtt)) if rtt.size else float("nan"),
            "roundtrip_p99_us": float(np.percentile(rtt, 99)) if rtt.size else float("nan"),
            "roundtrip_samples": int(rtt.size),
            "roundtrip_lost": int(lost),
            "loop_rate_hz": float(stats.loop_rate_hz),
            "target_rate_hz": float(rate_hz),
            "overrun_fraction": float(stats.overrun_fraction),
            "overruns": int(stats.overruns),
            "cycles": int(stats.cycles),
            "duration_s": float(stats.elapsed_s),
            "cycle_work_median_us": float(stats.work_median_us),
            "cycle_work_p99_us": float(stats.work_p99_us),
            "local_step_median_us": local_us,
            "rr_overhead_median_us": float(stats.work_median_us - local_us),
            "final_position_error_m": float(stats.last.position_error_norm)
            if stats.last is not None
            else float("nan"),
            "robot": robot_name,
            "service_period_us": 1e6 / 500.0,
        }
    }


def format_rr_table(result: dict) -> str:
    """A plain-text table of :func:`run_rr_bench`'s result."""
    r = result["rr"]
    rows = [
        ("round trip median", f"{r['roundtrip_median_us']:.0f} µs"),
        ("round trip p99", f"{r['roundtrip_p99_us']:.0f} µs"),
        ("round-trip probes (lost)", f"{r['roundtrip_samples']} ({r['roundtrip_lost']})"),
        ("loop rate", f"{r['loop_rate_hz']:.1f} Hz of {r['target_rate_hz']:.0f} Hz"),
        ("overrun fraction", f"{100 * r['overrun_fraction']:.1f} % of {r['cycles']} cycles"),
        ("cycle work median", f"{r['cycle_work_median_us']:.0f} µs"),
        ("cycle work p99", f"{r['cycle_work_p99_us']:.0f} µs"),
        ("local step median (baseline)", f"{r['local_step_median_us']:.0f} µs"),
        ("RR overhead per cycle (median)", f"{r['rr_overhead_median_us']:.0f} µs"),
        ("final position error", f"{r['final_position_error_m']:.2e} m"),
    ]  # fmt: skip
    width = max(len(k) for k, _ in rows)
    lines = [f"Robot Raconteur loopback ({r['robot']}, {r['duration_s']:.1f} s)"]
    lines += [f"  {k:<{width}}  {v}" for k, v in rows]
    return "\n".join(lines)

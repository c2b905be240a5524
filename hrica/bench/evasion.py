r"""The ``evade`` rows of ``hrica bench avoidance``: the safe cycles and their QP alone.

Cycles (interleaved rounds on the same cloud and trajectory as the avoidance bench, so that a
disturbance of the shared machine falls on all of them):

- ``paper``: ``RobotState.update`` + :meth:`~hrica.controller.AvoidanceController.step`;
- ``ssm``: the same inside :class:`~hrica.safety.SafetyLayer` with the directional SSM;
- ``evade``: the ``ssm`` cycle plus the velocity dampers of
  :class:`~hrica.safety.EvasionLayer` (the paper's table as a fixture, self-collision pairs).

The people walk toward the arm at 1 m/s (their ``velocity``), so the dampers bind.

QP alone: every projection the ``evade`` cycles solved (rows, box, ū) is solved again, timed
per call, by

- ``daqp``: :func:`hrica.safety.qp.project_weighted` (the product's solver, DAQP);
- ``proxqp_warm``: ProxQP (proxsuite, dense) with its workspace kept across the 500 Hz
  sequence and warm-started with the previous solution (``update`` + ``solve``);
- ``proxqp_cold``: ``proxsuite.proxqp.dense.solve`` per problem;
- ``ssm_active_set``: the SSM's own NNLS + primal active set (``project_command``, W = I),
  on the hard version of each problem.

reported with the constraint count (rows besides the box) and the largest difference of each
solver's point from DAQP's.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ..obstacles import Obstacle
from ..robots import load_robot
from ..state import RobotState

__all__ = ["EVASION_TARGETS_US", "format_evasion_rows", "run_evasion_bench"]

#: The issue's targets for the evade cycle and its QP [µs].
EVASION_TARGETS_US = {"evade_median_us": 300.0, "evade_p99_us": 1000.0, "qp_median_us": 50.0}


def _stats(ns: list[int]) -> dict[str, float]:
    us = np.asarray(ns, dtype=float) / 1e3
    return {
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "n": len(us),
    }


def _timed(fn: Callable[[NDArray], object], items) -> list[int]:
    out = []
    enabled = gc.isenabled()
    gc.disable()
    try:
        for x in items:
            t0 = time.perf_counter_ns()
            fn(x)
            out.append(time.perf_counter_ns() - t0)
    finally:
        if enabled:
            gc.enable()
    return out


def _cycles(robot, obstacles: list[Obstacle], problems: list):
    from ..controller import AvoidanceController
    from ..references.sample import ReferenceSample
    from ..safety import EvasionLayer, SafetyLayer, SpeedSeparationMonitor
    from ..safety.evasion import scene_fixtures
    from ..scene import paper_environment

    out = {}
    for name in ("paper", "ssm", "evade"):
        state = RobotState(robot)
        ctrl = AvoidanceController(robot)
        ref = ReferenceSample(state.ee_position, np.zeros(3), state.ee_quaternion, np.zeros(3))
        if name == "paper":

            def cycle(q, state=state, ctrl=ctrl, ref=ref):
                state.update(q)
                return ctrl.step(state, ref, obstacles).u

        else:
            ev = None
            if name == "evade":
                ev = EvasionLayer(robot, fixtures=scene_fixtures(paper_environment()))
            layer = SafetyLayer(ctrl, ssm=SpeedSeparationMonitor(robot), evasion=ev)

            def cycle(q, state=state, layer=layer, ref=ref, record=name == "evade"):
                state.update(q)
                safe = layer.step(state, ref, obstacles, 0.0)
                if record and safe.evasion is not None:
                    e = safe.evasion
                    box = layer.evasion.box(state.q)
                    problems.append((e.nominal, e.rows.A, e.rows.b, e.rows.soft, *box))
                return safe.u

        out[name] = cycle
    return out


def _qp_solvers(weights: NDArray[np.float64]):
    import proxsuite

    from ..safety.qp import project_weighted
    from ..safety.ssm import project_command

    def daqp_(p):
        u_bar, A, b, soft, lo, hi = p
        return project_weighted(u_bar, weights, A, b, lo, hi, soft).u

    def cold(p):
        u_bar, A, b, _, lo, hi = p
        H = np.diag(weights)
        return proxsuite.proxqp.dense.solve(
            H=H, g=-weights * u_bar, C=A, l=np.full(len(b), -1e20), u=b, l_box=lo, u_box=hi
        ).x

    class Warm:
        def __init__(self):
            self.qp = None
            self.m = -1

        def __call__(self, p):
            u_bar, A, b, _, lo, hi = p
            n, m = u_bar.size, len(b)
            H = np.diag(weights)
            lb = np.full(m, -1e20)
            if self.qp is None or m != self.m:  # new dimensions: a new workspace
                self.qp = proxsuite.proxqp.dense.QP(n, 0, m, True)
                self.qp.settings.initial_guess = (
                    proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
                )
                self.qp.init(H, -weights * u_bar, None, None, A, lb, b, lo, hi)
                self.m = m
            else:
                self.qp.update(H, -weights * u_bar, None, None, A, lb, b, lo, hi, False)
            self.qp.solve()
            return self.qp.results.x.copy()

    def active_set(p):
        u_bar, A, b, soft, lo, hi = p
        # the SSM's solver has no slack: the hard problem with the soft rows' b ≥ A·0 = 0
        return project_command(u_bar, A, np.maximum(b, 0.0), lo, hi)

    return {
        "daqp": daqp_,
        "proxqp_warm": Warm(),
        "proxqp_cold": cold,
        "ssm_active_set": active_set,
    }


def run_evasion_bench(
    qs: NDArray[np.float64],
    clouds: list[NDArray[np.float64]],
    resolution: float = 0.02,
    rounds: int = 5,
) -> dict:
    """Time the three cycles on ``qs`` (the avoidance bench's trajectory) with one obstacle
    per cloud of ``clouds``, then their QPs alone (module docstring)."""
    robot = load_robot("dia10_left")
    obstacles = []
    for pts in clouds:
        o = Obstacle.from_points(pts, resolution, label="person")
        o.velocity[:] = (-1.0, 0.0, 0.0)  # walking at the robot (the base is at the origin)
        obstacles.append(o)
    problems: list = []
    cycles = _cycles(robot, obstacles, problems)
    for cycle in cycles.values():  # warm-up (octree warm starts, caches)
        for q in qs[-20:]:
            cycle(q)
    problems.clear()
    blocks = np.array_split(np.arange(len(qs)), max(1, min(rounds, len(qs))))
    times: dict[str, list[int]] = {k: [] for k in cycles}
    for block in blocks:
        for name, cycle in cycles.items():
            times[name] += _timed(cycle, qs[block])
    out: dict = {k: _stats(v) for k, v in times.items()}
    paper = out["paper"]["median_us"]
    out["ratio_ssm_over_paper"] = out["ssm"]["median_us"] / paper
    out["ratio_evade_over_paper"] = out["evade"]["median_us"] / paper
    rows = np.array([len(p[2]) for p in problems])
    out["constraints"] = {
        "median": float(np.median(rows)) if rows.size else 0.0,
        "max": int(rows.max()) if rows.size else 0,
        "box": int(robot.nv),
        "problems": len(problems),
    }
    qp = {}
    solvers = _qp_solvers(np.ones(robot.nv))
    ref = [solvers["daqp"](p) for p in problems]
    for name, fn in solvers.items():
        try:
            t = _timed(fn, problems)
            xs = [fn(p) for p in problems]
        except ImportError:  # proxsuite missing: only DAQP and the active set
            continue
        qp[name] = _stats(t) if t else {"median_us": float("nan"), "p99_us": float("nan")}
        hard = [i for i, p in enumerate(problems) if np.all(p[2] >= 0)]
        diffs = [float(np.max(np.abs(xs[i] - ref[i]))) for i in hard]
        qp[name]["max_diff_vs_daqp"] = max(diffs) if diffs else 0.0
    out["qp"] = qp
    ev = out["evade"]
    t = EVASION_TARGETS_US
    out["targets"] = dict(t)
    out["meets_targets"] = {
        "evade_median": bool(ev["median_us"] <= t["evade_median_us"]),
        "evade_p99": bool(ev["p99_us"] <= t["evade_p99_us"]),
        "qp_median": bool(qp["daqp"]["median_us"] <= t["qp_median_us"]),
    }
    return out


def format_evasion_rows(r: dict) -> list[str]:
    """Table lines of :func:`run_evasion_bench`'s result."""
    c = r["constraints"]
    lines = [
        f"safe cycles (people walking at the arm at 1 m/s){'':<4}{'median [us]':>13}"
        f"{'p99 [us]':>11}{'/ paper':>10}",
    ]
    paper = r["paper"]["median_us"]
    for v in ("paper", "ssm", "evade"):
        lines.append(
            f"  {v:<50}{r[v]['median_us']:>13.1f}{r[v]['p99_us']:>11.1f}"
            f"{r[v]['median_us'] / paper:>10.2f}"
        )
    lines.append(
        f"evade QP alone: {c['problems']} problems, {c['median']:.0f} rows median "
        f"({c['max']} max) + {c['box']} box bounds, n = {c['box']}"
    )
    for name, s in r["qp"].items():
        lines.append(
            f"  {name:<16}{s['median_us']:>10.1f} us median {s['p99_us']:>10.1f} us p99"
            f"   max |u - u_daqp| {s['max_diff_vs_daqp']:.1e}"
        )
    t, m = r["targets"], r["meets_targets"]

    def ok(flag: bool) -> str:
        return "met" if flag else "NOT met"

    lines.append(
        f"targets: evade median <= {t['evade_median_us']:.0f} us {ok(m['evade_median'])}, "
        f"p99 <= {t['evade_p99_us']:.0f} us {ok(m['evade_p99'])}, QP median <= "
        f"{t['qp_median_us']:.0f} us {ok(m['qp_median'])}"
    )
    return lines

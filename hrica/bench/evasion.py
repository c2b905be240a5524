r"""The ``evade`` rows of ``hrica bench avoidance``: the safe cycles and their QP alone.

Cycles (interleaved rounds on the same cloud and trajectory as the avoidance bench, so that a
disturbance of the shared machine falls on all of them):

- ``paper``: ``RobotState.update`` + :meth:`~hrica.controller.AvoidanceController.step`;
- ``ssm``: the same inside :class:`~hrica.safety.SafetyLayer` with the directional SSM;
- ``evade``: the ``ssm`` cycle plus the velocity dampers of
  :class:`~hrica.safety.EvasionLayer` (the paper's table as a fixture, self-collision pairs).

The people walk toward the arm at 1 m/s (their ``velocity``), so the dampers bind.

QP alone: every projection the ``evade`` cycles solve (rows, box, ū; recorded in an untimed
second pass over the same trajectory, which also gives the constraint count printed beside
the ``evade`` row) is solved again, timed
per call in interleaved rounds, on two sets — the cloud's (few rows: one obstacle) and that of
the 15 ground-truth body capsules of a person against the arm (tens of rows) — by

- ``daqp_as_solved``: the product's call (:class:`hrica.safety.qp.WeightedProjection`) on
  the problem as the layer posed it (with the bisection when the damper set is empty);
- ``daqp``: the same solver on the feasible version b ← max(b, 0) that every solver below
  solves (one problem for all);
- ``proxqp_warm``: ProxQP (proxsuite, dense) with its workspace kept across the 500 Hz
  sequence and warm-started with the previous solution (``update`` + ``solve``);
- ``proxqp_cold``: ``proxsuite.proxqp.dense.solve`` per problem (both only when proxsuite
  is installed: it is the comparison, not a dependency);
- ``ssm_project_command``: the SSM's ``project_command`` (DAQP since issue #12, with its row
  normalisation and input checks).

reported with the constraint count (rows besides the box) and the largest difference of each
solver's point from DAQP's. The cycles also report their median thread CPU time
(``cpu_median_us``, ``time.thread_time_ns``): on a loaded machine the wall-clock time counts
the time the process waited for a core, the CPU time does not.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..obstacles import Obstacle
from ..robots import load_robot
from ..state import RobotState
from ._timing import stats_ns, time_each

__all__ = ["EVASION_TARGETS_US", "format_evasion_rows", "run_evasion_bench"]

#: The issue's targets for the evade cycle and its QP [µs].
EVASION_TARGETS_US = {"evade_median_us": 300.0, "evade_p99_us": 1000.0, "qp_median_us": 50.0}


def _record(problems: list | None, layer, state: RobotState, safe) -> None:
    """Append the evasion QP of the cycle (ū, rows, bounds, soft, box) to ``problems``."""
    e = safe.evasion
    if problems is not None and e is not None:
        box = layer.evasion.box(state.q)
        problems.append((e.nominal, e.rows.A, e.rows.b, e.rows.soft, *box))


def _cycles(robot, obstacles: list[Obstacle], problems: list | None):
    """The three cycles; the ``evade`` cycle appends its QP to ``problems`` (None: it does
    not, as timed: the recording would be timed with it)."""
    from ..control.avoidance import AvoidanceController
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
                if record:
                    _record(problems, layer, state, safe)
                return safe.u

        out[name] = cycle
    return out


def _qp_solvers(weights: NDArray[np.float64]):
    """Solvers of the *same* QP (the rows with b ← max(b, 0): every instance contains u = 0,
    so it is feasible and all solvers solve one problem), and DAQP on the problem as the
    layer solved it (``daqp_as_solved``: with the bisection of an empty damper set)."""
    from ..safety.qp import WeightedProjection
    from ..safety.ssm import project_command

    proj = WeightedProjection(weights)

    def as_solved(p):
        u_bar, A, b, soft, lo, hi = p
        return proj.solve(u_bar, A, b, lo, hi, soft).u

    def daqp_(p):
        u_bar, A, b, _, lo, hi = p
        return proj.solve(u_bar, A, np.maximum(b, 0.0), lo, hi).u

    def active_set(p):
        u_bar, A, b, _, lo, hi = p
        return project_command(u_bar, A, np.maximum(b, 0.0), lo, hi)

    out = {"daqp_as_solved": as_solved, "daqp": daqp_, "ssm_project_command": active_set}
    try:
        import proxsuite
    except ImportError:  # the comparison, not a dependency
        return out

    def cold(p):
        u_bar, A, b, _, lo, hi = p
        H = np.diag(weights)
        return proxsuite.proxqp.dense.solve(
            H=H, g=-weights * u_bar, C=A, l=np.full(len(b), -1e20), u=np.maximum(b, 0.0),
            l_box=lo, u_box=hi,
        ).x  # fmt: skip

    class Warm:
        def __init__(self):
            self.qp = None
            self.m = -1

        def __call__(self, p):
            u_bar, A, b, _, lo, hi = p
            n, m = u_bar.size, len(b)
            H = np.diag(weights)
            lb, ub = np.full(m, -1e20), np.maximum(b, 0.0)
            if self.qp is None or m != self.m:  # new dimensions: a new workspace
                self.qp = proxsuite.proxqp.dense.QP(n, 0, m, True)
                self.qp.settings.initial_guess = (
                    proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
                )
                self.qp.init(H, -weights * u_bar, None, None, A, lb, ub, lo, hi)
                self.m = m
            else:
                self.qp.update(H, -weights * u_bar, None, None, A, lb, ub, lo, hi, False)
            self.qp.solve()
            return self.qp.results.x.copy()

    out.update(proxqp_warm=Warm(), proxqp_cold=cold)
    return out


def _body_capsules(robot) -> list[Obstacle]:
    """The 15 body capsules of the scene's person standing 0.25 m in front of the left arm's
    elbow, declared walking at the robot at 1 m/s."""
    from ..safety.soak import capsule_obstacle
    from ..scene import KeyframedWalk

    motion = KeyframedWalk([(0.0, 0.95, 0.6)])
    ha, hb = motion.model.segments(motion.pose(0.0))
    v = np.array([-1.0, 0.0, 0.0])
    radii = motion.model.radii
    return [capsule_obstacle(ha[k], hb[k], float(radii[k]), v) for k in range(len(ha))]


def _qp_rows(problems: list, n: int) -> dict:
    """Every solver of :func:`_qp_solvers` on ``problems``: times, the share of problems
    the layer had to relax, and the largest difference of each point from DAQP's on the same
    (feasible) problem."""
    rows = np.array([len(p[2]) for p in problems])
    out: dict = {
        "constraints": {
            "median": float(np.median(rows)) if rows.size else 0.0,
            "max": int(rows.max()) if rows.size else 0,
            "box": int(n),
            "problems": len(problems),
        }
    }
    if not problems:
        return out
    solvers = _qp_solvers(np.ones(n))
    ref = [solvers["daqp"](p) for p in problems]
    out["constraints"]["relaxed"] = int(sum(np.any(p[2] < 0) for p in problems))
    times: dict[str, list[int]] = {name: [] for name in solvers}
    for block in np.array_split(np.arange(len(problems)), 5):  # interleaved rounds
        for name, fn in solvers.items():
            times[name] += time_each(fn, [problems[i] for i in block])
    for name, fn in solvers.items():
        xs = [fn(p) for p in problems]
        out[name] = stats_ns(times[name])
        if name != "daqp_as_solved":
            diffs = [float(np.max(np.abs(x - r))) for x, r in zip(xs, ref, strict=True)]
            out[name]["max_diff_vs_daqp"] = max(diffs)
    return out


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
    cycles = _cycles(robot, obstacles, None)  # timed without recording the QPs
    for cycle in cycles.values():  # warm-up (octree warm starts, caches)
        for q in qs[-20:]:
            cycle(q)
    blocks = np.array_split(np.arange(len(qs)), max(1, min(rounds, len(qs))))
    times: dict[str, list[int]] = {k: [] for k in cycles}
    cpu: dict[str, list[int]] = {k: [] for k in cycles}
    for block in blocks:
        for name, cycle in cycles.items():
            times[name] += time_each(cycle, qs[block], cpu[name])
    out: dict = {k: stats_ns(v) for k, v in times.items()}
    for k, v in cpu.items():  # the thread's CPU time: preemption by other load left out
        out[k]["cpu_median_us"] = float(np.median(v)) / 1e3
    out["cpu_ratio_ssm_over_paper"] = out["ssm"]["cpu_median_us"] / out["paper"]["cpu_median_us"]
    out["cpu_ratio_evade_over_paper"] = (
        out["evade"]["cpu_median_us"] / out["paper"]["cpu_median_us"]
    )
    # the QPs of the evade cycles, and the constraint count per cycle: the same cycles again,
    # untimed, recording each cycle's QP
    problems: list = []
    record = _cycles(robot, obstacles, problems)["evade"]
    for q in qs:
        record(q)
    rows = np.array([len(p[2]) for p in problems])
    out["evade"]["constraints_median"] = float(np.median(rows)) if rows.size else 0.0
    out["evade"]["constraints_max"] = int(rows.max()) if rows.size else 0
    paper = out["paper"]["median_us"]
    out["ratio_ssm_over_paper"] = out["ssm"]["median_us"] / paper
    out["ratio_evade_over_paper"] = out["evade"]["median_us"] / paper
    # a second set of QPs with many rows: the 15 ground-truth body capsules of a person
    # standing against the arm (the soak's sensing), walking at it at 1 m/s
    many: list = []
    capsules = _body_capsules(robot)
    evade_many = _cycles(robot, capsules, many)["evade"]
    for q in qs:
        evade_many(q)
    out["qp"] = {
        "cloud": _qp_rows(problems, robot.nv),
        "capsules": _qp_rows(many, robot.nv),
    }
    ev = out["evade"]
    t = EVASION_TARGETS_US
    out["targets"] = dict(t)
    out["meets_targets"] = {
        "evade_median": bool(ev["median_us"] <= t["evade_median_us"]),
        "evade_p99": bool(ev["p99_us"] <= t["evade_p99_us"]),
        "qp_median": bool(out["qp"]["cloud"]["daqp"]["median_us"] <= t["qp_median_us"]),
    }
    return out


def format_evasion_rows(r: dict) -> list[str]:
    """Table lines of :func:`run_evasion_bench`'s result."""
    lines = [
        f"safe cycles (people walking at the arm at 1 m/s){'':<4}{'median [us]':>13}"
        f"{'p99 [us]':>11}{'/ paper':>10}{'CPU median':>12}{'/ paper':>9}",
    ]
    paper = r["paper"]["median_us"]
    for v in ("paper", "ssm", "evade"):
        cpu = r[v].get("cpu_median_us", float("nan"))
        cpu_paper = r["paper"].get("cpu_median_us", float("nan"))
        rows = ""
        if "constraints_median" in r[v]:
            rows = (
                f"   {r[v]['constraints_median']:.0f} rows median "
                f"({r[v]['constraints_max']} max) + box"
            )
        lines.append(
            f"  {v:<50}{r[v]['median_us']:>13.1f}{r[v]['p99_us']:>11.1f}"
            f"{r[v]['median_us'] / paper:>10.2f}{cpu:>12.1f}{cpu / cpu_paper:>9.2f}{rows}"
        )
    for which, title in (("cloud", "the cloud"), ("capsules", "15 body capsules")):
        q = r["qp"][which]
        c = q["constraints"]
        lines.append(
            f"evade QP alone, {title}: {c['problems']} problems, {c['median']:.0f} rows median "
            f"({c['max']} max) + {c['box']} box bounds, n = {c['box']}"
        )
        lines.append(
            f"  ({c.get('relaxed', 0)} with a demanded retreat; below, the same feasible QP "
            f"b <- max(b, 0) for every solver)"
        )
        for name in ("daqp_as_solved", "daqp", "proxqp_warm", "proxqp_cold", "ssm_project_command"):
            if name not in q:
                continue
            s = q[name]
            diff = s.get("max_diff_vs_daqp")
            tail = "" if diff is None else f"   max |u - u_daqp| {diff:.1e}"
            lines.append(
                f"  {name:<16}{s['median_us']:>10.1f} us median {s['p99_us']:>10.1f} us p99" + tail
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

r"""The reactive controllers' common benchmark scene beside mink (``hrica bench peers``).

Scene (issue #15): the Panda (``load_robot("panda")``, 12 movable capsules) at its home pose,
two known spheres ``Obstacle.from_shape(coal.Sphere(0.05), ...)`` at p₀ + (0, ±0.36, −0.15) m
(p₀ the TCP at the start), and the TCP following a circle of radius 0.15 m in the y–z plane,

    p_d(t) = p₀ + 0.15 (0, cos ωt − 1, sin ωt) [m],   ω = 2π / 2 s,   orientation held,

at 500 Hz: 100 untimed warm-up steps, then 1,000 timed steps of ``state.update(θ)`` +
:meth:`~hrica.control.AvoidanceController.step` (the robot follows the command exactly:
θ ← θ + u Δt). Measured for the detection distances η_lim = ρ = 0.1, 0.3 and 0.6 m (the
paper's), with the tracking error ‖p_d − p‖ and the smallest capsule–sphere distance over
the run (closed form, the same function for both controllers).

With the optional extra ``peers`` (mink, mujoco, daqp) the same run also drives the same Panda
in MuJoCo with mink: the MJCF is generated from the Pinocchio model that hrica builds from
example-robot-data's ``panda_collision.urdf`` (the same joint placements and axes, the
capsules merged from cylinder + end spheres, the fingers fixed), and each step is
``Configuration.update(θ)`` + ``solve_ik`` (a ``FrameTask`` on the TCP, ``ConfigurationLimit``
and ``CollisionAvoidanceLimit`` between every movable capsule and the two spheres with
``collision_detection_distance`` = η_lim, solver daqp) on the same trajectory. All variants run
in interleaved rounds (:func:`~hrica.bench._timing.interleaved_rounds`: each round runs the
next block of steps of every variant in turn, the order turned by one each round so that no
variant always runs first), so a disturbance of the shared machine falls on all of them; the
ratio hrica/mink per detection distance is the number to read (< 1: hrica is faster).

``evade``: the same hrica controller followed by the evasion layer
(:class:`hrica.safety.EvasionLayer` with its defaults and the arm's self-collision pairs: the
velocity dampers of issue #12, a QP per step), timed as one cycle ``state.update`` + ``step`` +
``EvasionLayer.compute``; it is given the cycle's link distances when η_lim covers the dampers'
influence distance d_i, and measures its own otherwise.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Sequence

import coal
import numpy as np
import pinocchio as pin

from .. import fast
from .._realtime import limit_blas_threads
from ..exceptions import InvalidParameterError
from ..obstacles import Obstacle
from ..robots import load_robot
from ..state import RobotState
from ._timing import interleaved_rounds, round_stats, stats_ns, time_each

__all__ = ["PEERS_TARGETS_US", "format_peers_table", "run_peers_bench"]

_RADIUS, _PERIOD, _DT = 0.15, 2.0, 1.0 / 500.0  # [m], [s], [s]
_SPHERE_R = 0.05  # [m]
_OFFSETS = ((0.0, 0.36, -0.15), (0.0, -0.36, -0.15))  # [m] from the start TCP
_ETAS = (0.1, 0.3, 0.6)  # [m]

#: The issue's median targets per detection distance [µs].
PEERS_TARGETS_US = {"0.1": 50.0, "0.3": 60.0, "0.6": 80.0}


class _Scene:
    """The robot, its start, the sphere centres and the circle p_d(t)."""

    def __init__(self) -> None:
        self.robot = load_robot("panda")
        state = RobotState(self.robot)
        self.q0 = self.robot.q_home.copy()
        self.p0 = state.ee_position
        self.quat0 = state.ee_quaternion
        self.centres = [self.p0 + np.array(o) for o in _OFFSETS]

    def obstacles(self) -> list[Obstacle]:
        return [
            Obstacle.from_shape(coal.Sphere(_SPHERE_R), pin.SE3(np.eye(3), c), label=f"sphere {i}")
            for i, c in enumerate(self.centres)
        ]

    def target(self, step: int) -> tuple[np.ndarray, np.ndarray]:
        """p_d and ṗ_d at step ``step`` (t = step Δt)."""
        w = 2.0 * math.pi / _PERIOD
        t = step * _DT
        p = self.p0 + _RADIUS * np.array([0.0, math.cos(w * t) - 1.0, math.sin(w * t)])
        v = _RADIUS * w * np.array([0.0, -math.sin(w * t), math.cos(w * t)])
        return p, v

    def min_distance(self, state: RobotState) -> float:
        """Smallest movable capsule–sphere distance [m] (closed form)."""
        from ..geometry import capsule_distances

        caps = [c for c in state.capsules() if c.joint > 0]
        a = np.array([c.a for c in caps])
        b = np.array([c.b for c in caps])
        r = np.array([c.radius for c in caps])
        best = math.inf
        for c in self.centres:
            d = capsule_distances(a, b, r, c[None, :], c[None, :], _SPHERE_R)
            best = min(best, float(d.min()))
        return best


class _Run:
    """One controller on the scene: ``step()`` advances one cycle, timed inside."""

    name: str
    times: list[int]

    def __init__(self, scene: _Scene) -> None:
        self.scene = scene
        self.k = 0
        self.times = []
        self.samples: list[tuple[np.ndarray, np.ndarray]] = []  # (θ, p_d) of each timed step

    def run_block(self, block: np.ndarray) -> list[int]:
        """The next ``len(block)`` timed steps; their times [ns]."""
        start = len(self.times)
        for _ in block:
            self.step(True)  # type: ignore[attr-defined]  # each controller's own
        return self.times[start:]

    def advance(self, q: np.ndarray, u: np.ndarray, p_d: np.ndarray, ns: int | None) -> None:
        """After a step at θ = ``q`` with command ``u``: keep its time [ns] and (θ, p_d)
        (unless ``ns`` is None: warm-up), then θ ← θ + u Δt.

        The tracking error and the distances are computed afterwards (:meth:`metrics`), so
        the bench's own bookkeeping does not run between the timed steps (it evicted the
        controllers' caches and roughly doubled every timed part, hrica's and mink's alike)."""
        if ns is not None:
            self.times.append(ns)
            self.samples.append((q, p_d))
        self.q = q + u * _DT
        self.k += 1

    def metrics(self) -> tuple[np.ndarray, float]:
        """‖p_d − p‖ [m] of every timed step, (steps,), and the smallest movable
        capsule–sphere distance over them [m], from the recorded θ."""
        state = RobotState(self.scene.robot)
        track, min_d = [], math.inf
        for q, p_d in self.samples:
            state.update(q)
            track.append(float(np.linalg.norm(p_d - state.ee_position)))
            min_d = min(min_d, self.scene.min_distance(state))
        return np.asarray(track), min_d


class _HricaRun(_Run):
    def __init__(
        self, scene: _Scene, eta: float, compiled: bool = True, evade: bool = False
    ) -> None:
        from ..control import AvoidanceController

        super().__init__(scene)
        self.name = f"hrica {eta:g}" + (" evade" if evade else "")
        self.compiled = compiled
        self.state = RobotState(scene.robot)
        self.ctrl = AvoidanceController(scene.robot, eta_lim=eta, rho=eta)
        self.obstacles = scene.obstacles()
        self.q = scene.q0.copy()
        self.zero = np.zeros(3)
        self.layer = None
        if evade:
            from ..safety import EvasionLayer

            self.layer = EvasionLayer(scene.robot)
            # the cycle's distances serve the dampers when they reach d_i
            self.share = eta >= self.layer.params.influence

    def _cycle(self, q: np.ndarray, ref) -> np.ndarray:
        self.state.update(q)
        step = self.ctrl.step(self.state, ref, self.obstacles)
        if self.layer is None:
            return step.u
        dist = step.field.distances if self.share else None
        return self.layer.compute(self.state, step.u, self.obstacles, dist).u

    def step(self, timed: bool) -> None:
        from ..references.sample import ReferenceSample

        p_d, v_d = self.scene.target(self.k)
        ref = ReferenceSample(p_d, v_d, self.scene.quat0, self.zero)
        q = self.q
        with contextlib.nullcontext() if self.compiled else fast.disabled():
            t0 = time.perf_counter_ns()
            u = self._cycle(q, ref)
            t1 = time.perf_counter_ns()
        self.advance(q, u, p_d, t1 - t0 if timed else None)


def _mjcf(robot, centres: Sequence[np.ndarray]) -> tuple[str, list[str]]:
    """MJCF of the Pinocchio model (bodies per joint, hinge axes, capsules, a TCP site) and the
    two spheres; returns the XML and the names of the movable capsules."""

    def pose(M: pin.SE3) -> str:
        x, y, z, w = pin.Quaternion(M.rotation).coeffs()
        t = M.translation
        return (
            f'pos="{t[0]:.17g} {t[1]:.17g} {t[2]:.17g}" quat="{w:.17g} {x:.17g} {y:.17g} {z:.17g}"'
        )

    model = robot.model
    children: dict[int, list[int]] = {}
    for j in range(1, model.njoints):
        children.setdefault(int(model.parents[j]), []).append(j)
    geoms: dict[int, list[str]] = {}
    movable = []
    for go in robot.collision_model.geometryObjects:
        g = go.geometry
        if not isinstance(g, coal.Capsule):
            raise InvalidParameterError(f"the peers bench needs capsules, {go.name} is not one")
        j = int(go.parentJoint)
        geoms.setdefault(j, []).append(
            f'<geom name="{go.name}" type="capsule" size="{g.radius:.17g} {g.halfLength:.17g}" '
            f"{pose(go.placement)}/>"
        )
        if j > 0:
            movable.append(go.name)
    tcp = model.frames[model.getFrameId(robot.ee_frame)]
    tcp_site = f'<site name="tcp" {pose(tcp.placement)}/>'

    def body(j: int) -> str:
        jm = model.joints[j]
        axis = {"JointModelRX": "1 0 0", "JointModelRY": "0 1 0", "JointModelRZ": "0 0 1"}
        if jm.shortname() not in axis:
            raise InvalidParameterError(f"unsupported joint type {jm.shortname()}")
        lo, hi = model.lowerPositionLimit[jm.idx_q], model.upperPositionLimit[jm.idx_q]
        inner = [
            f'<joint name="{model.names[j]}" type="hinge" axis="{axis[jm.shortname()]}" '
            f'range="{lo:.17g} {hi:.17g}" limited="true"/>',
            '<inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>',
            *geoms.get(j, []),
        ]
        if int(tcp.parentJoint) == j:
            inner.append(tcp_site)
        inner += [body(c) for c in children.get(j, [])]
        return f'<body name="b{j}" {pose(model.jointPlacements[j])}>' + "".join(inner) + "</body>"

    spheres = "".join(
        f'<geom name="obstacle{i}" type="sphere" size="{_SPHERE_R}" '
        f'pos="{c[0]:.17g} {c[1]:.17g} {c[2]:.17g}" contype="0" conaffinity="0"/>'
        for i, c in enumerate(centres)
    )
    world = "".join(geoms.get(0, [])) + spheres + "".join(body(c) for c in children.get(0, []))
    xml = (
        '<mujoco model="panda"><compiler angle="radian"/><option timestep="0.002"/>'
        f"<worldbody>{world}</worldbody></mujoco>"
    )
    return xml, movable


class _MinkRun(_Run):
    def __init__(self, scene: _Scene, eta: float) -> None:
        import mink
        import mujoco

        super().__init__(scene)
        self.name = f"mink {eta:g}"
        self.mink = mink
        xml, movable = _mjcf(scene.robot, scene.centres)
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.conf = mink.Configuration(self.model)
        self.task = mink.FrameTask("tcp", "site", position_cost=1.0, orientation_cost=1.0)
        obstacles = [f"obstacle{i}" for i in range(len(scene.centres))]
        self.limits = [
            mink.ConfigurationLimit(self.model),
            mink.CollisionAvoidanceLimit(
                self.model, [(movable, obstacles)], collision_detection_distance=eta
            ),
        ]
        self.q = scene.q0.copy()
        self.rot = mink.SO3.from_matrix(pin.Quaternion(*scene.quat0).matrix())  # (w, x, y, z)

    def step(self, timed: bool) -> None:
        mink = self.mink
        p_d, _ = self.scene.target(self.k)
        self.task.set_target(mink.SE3.from_rotation_and_translation(self.rot, p_d))
        q = self.q
        t0 = time.perf_counter_ns()
        self.conf.update(q)
        v = mink.solve_ik(self.conf, [self.task], _DT, "daqp", limits=self.limits)
        t1 = time.perf_counter_ns()
        self.advance(q, v, p_d, t1 - t0 if timed else None)


def _have_peers() -> bool:
    try:
        import daqp  # noqa: F401
        import mink  # noqa: F401
        import mujoco  # noqa: F401
    except ImportError:
        return False
    return True


def run_peers_bench(
    steps: int = 1000,
    warmup: int = 100,
    rounds: int = 10,
    *,
    etas: Sequence[float] = _ETAS,
    mink: bool | None = None,
    evade: bool = True,
) -> dict:
    """Run the scene for every detection distance; returns ``{"peers": {...}}``.

    Args:
        steps: Timed steps per variant (> 0).
        warmup: Untimed steps before them (≥ 0).
        rounds: Interleaved rounds the timed steps are split into.
        etas: Detection distances η_lim = ρ [m].
        mink: Run mink too (``None``: when the ``peers`` extra is installed).
        evade: Run the ``evade`` variant too (hrica + :class:`~hrica.safety.EvasionLayer`).

    Returns:
        ``{"peers": {"0.1": {"median_us", "p99_us", "tracking_error_m": {...},
        "min_distance_m", "mink": {...}, "ratio_hrica_over_mink", "fast_off": {...},
        "ratio_fast_off_over_hrica", "evade": {...}, "ratio_evade_over_mink",
        "ratio_evade_over_hrica"}, ..., "reference_update": {...}, "setup": {...}}}``
        (``fast_off``: the same controller with :mod:`hrica.fast` off, every pair through
        Coal; ``evade``: with the evasion layer; ``reference_update``: ``RobotState.update``
        alone in the same rounds, the machine's speed).
    """
    for name, v, low in (("steps", steps, 1), ("warmup", warmup, 0), ("rounds", rounds, 1)):
        if isinstance(v, bool) or int(v) != v or v < low:
            raise InvalidParameterError(f"{name} must be an integer >= {low}, got {v!r}")
    blas = limit_blas_threads(1)  # at run time: numpy (and its OpenBLAS) is loaded already
    use_mink = _have_peers() if mink is None else bool(mink)
    scene = _Scene()
    runs: list[tuple[str, str, _Run]] = []
    for eta in etas:
        key = f"{float(eta):g}"
        runs.append((key, "hrica", _HricaRun(scene, float(eta))))
        if evade:
            runs.append((key, "evade", _HricaRun(scene, float(eta), evade=True)))
        if fast.enabled():  # the same controller with every pair through Coal (the baseline)
            runs.append((key, "coal", _HricaRun(scene, float(eta), compiled=False)))
        if use_mink:
            runs.append((key, "mink", _MinkRun(scene, float(eta))))
    for _, _, run in runs:
        for _ in range(int(warmup)):
            run.step(False)
    ref_state = RobotState(scene.robot)

    def reference(block: np.ndarray) -> list[int]:
        return time_each(lambda _: ref_state.update(scene.q0), block)

    n_rounds = max(1, min(int(rounds), int(steps)))
    times, ref = interleaved_rounds(
        {f"{kind} {key}": run.run_block for key, kind, run in runs}, steps, n_rounds, reference
    )
    out: dict = {}
    for key, kind, run in runs:
        tr, min_d = run.metrics()
        row = round_stats(times[f"{kind} {key}"])
        row["tracking_error_m"] = {"median": float(np.median(tr)), "max": float(tr.max())}
        row["min_distance_m"] = min_d
        if kind == "hrica":
            out[key] = {**row, "target_median_us": PEERS_TARGETS_US.get(key)}
        elif kind == "evade":
            out[key]["evade"] = row
            out[key]["ratio_evade_over_hrica"] = row["median_us"] / out[key]["median_us"]
        elif kind == "coal":
            out[key]["fast_off"] = row
            out[key]["ratio_fast_off_over_hrica"] = row["median_us"] / out[key]["median_us"]
        else:
            out[key]["mink"] = row
            out[key]["ratio_hrica_over_mink"] = out[key]["median_us"] / row["median_us"]
            if "evade" in out[key]:
                out[key]["ratio_evade_over_mink"] = (
                    out[key]["evade"]["median_us"] / row["median_us"]
                )
    out["reference_update"] = stats_ns([t for block in ref for t in block])
    out["setup"] = {
        "robot": scene.robot.name,
        "steps": int(steps),
        "warmup": int(warmup),
        "rounds": n_rounds,
        "circle_radius_m": _RADIUS,
        "period_s": _PERIOD,
        "rate_hz": 1.0 / _DT,
        "sphere_radius_m": _SPHERE_R,
        "mink": use_mink,
        "load_average": list(os.getloadavg()),
        "blas": blas,
    }
    return {"peers": out}


def format_peers_table(result: dict) -> str:
    """A plain-text table of :func:`run_peers_bench`'s result."""
    r = result["peers"] if "peers" in result else result
    s = r["setup"]
    ref = r["reference_update"]["median_us"]
    lines = [
        f"peers scene: {s['robot']}, two spheres, {s['circle_radius_m']} m circle in y-z, "
        f"{s['period_s']:g} s, {s['rate_hz']:.0f} Hz, {s['steps']} timed steps after "
        f"{s['warmup']} (load average {s['load_average'][0]:.2f})",
        f"{'eta_lim':>7}{'hrica med':>10}{'p99':>7}{'target':>7}{'/upd':>6}{'mink med':>9}"
        f"{'p99':>7}{'h/m':>6}{'evade med':>10}{'e/m':>6}{'track max [mm]':>15}"
        f"{'min dist [mm]':>14}{'fast off':>9}",
    ]

    def num(value: float | None, width: int, fmt: str) -> str:
        return f"{'-':>{width}}" if value is None else f"{value:>{width}{fmt}}"

    keys = [k for k in r if k not in ("setup", "reference_update")]
    for k in keys:
        row = r[k]
        mk, ev, off = row.get("mink"), row.get("evade"), row.get("fast_off")
        track = f"{row['tracking_error_m']['max'] * 1e3:.2f}"
        dist = f"{row['min_distance_m'] * 1e3:.1f}"
        if mk:
            track += f" / {mk['tracking_error_m']['max'] * 1e3:.2f}"
            dist += f" / {mk['min_distance_m'] * 1e3:.1f}"
        tgt = row.get("target_median_us")
        lines.append(
            f"{k:>7}{row['median_us']:>10.1f}{row['p99_us']:>7.0f}{num(tgt, 7, '.0f')}"
            f"{row['median_us'] / ref:>6.1f}"
            f"{num(mk and mk['median_us'], 9, '.1f')}{num(mk and mk['p99_us'], 7, '.0f')}"
            f"{num(row.get('ratio_hrica_over_mink'), 6, '.2f')}"
            f"{num(ev and ev['median_us'], 10, '.1f')}"
            f"{num(row.get('ratio_evade_over_mink'), 6, '.2f')}"
            f"{track:>15}{dist:>14}{num(off and off['median_us'], 9, '.1f')}"
        )
    lines.append(
        f"machine reference, RobotState.update alone: {ref:.1f} us (/upd: hrica median over it; "
        "h/m, e/m: hrica, hrica + EvasionLayer over mink; tracking / distance: hrica / mink; "
        "fast off: hrica with every pair through Coal)"
    )
    return "\n".join(lines)

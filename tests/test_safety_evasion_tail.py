"""The compiled evasion tail (:func:`hrica.safety._kernels.tail_kernel`) equals the definitions.

With :mod:`hrica.fast` on, :meth:`EvasionLayer.compute` after its checks is one compiled call
(the damper rows of the obstacles and fixtures, the self rows given, the joint dampers, the box,
the QP with its relaxation, the rates and the SSM's check). With it off, the numpy definitions
(``damper_rows``, ``_drop_flat``, the joint rows, the box, the QP in Python) run
(``EvasionLayer._composed``: compared on the same distances, since with it off the fixtures'
distances are Coal's, which agree with the compiled ones to 1e-9 m, not bit for bit).
Here both run on random distance sets — contacts, pairs inside d_s, demanded retreats that
empty the set (relaxed), approach caps, speed caps, stopping — with the joints near their
bounds and boxes placed around the arm (fixtures in range or clear): every row, label, bound,
the command, status, slacks and active set are the same bit for bit; the rates (a matrix
product, BLAS in both) to 1e-15. The layer's own path — the cap made of the SSM's v_r in the
kernel and the SSM's check in the same call — gives the same step as the definitions.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

import hrica
from hrica import fast
from hrica.avoidance.link_distances import LinkDistances
from hrica.obstacles import Obstacle
from hrica.safety import EvasionLayer
from hrica.safety._kernels import KERNELS
from hrica.state import RobotState

pytestmark = pytest.mark.skipif(not KERNELS, reason="numba is not installed")


def _distances(rng, links, n_o: int, n: int) -> LinkDistances:
    n_l = len(links)
    D = rng.uniform(-0.03, 0.55, (n_l, n_o))
    D[rng.random((n_l, n_o)) < 0.15] = 0.05  # inside d_s, a few exactly alike
    within = rng.random((n_l, n_o)) < 0.7
    normals = rng.normal(size=(n_l, n_o, 3))
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    grads = rng.normal(0, 0.3, (n_l, n_o, n))
    grads[rng.random((n_l, n_o)) < 0.1] = 0.0  # flat rows: left out
    pl, po = rng.normal(size=(2, n_l, n_o, 3))
    methods = np.full((n_l, n_o), "exact", dtype="<U7")
    return LinkDistances(
        links, (), tuple(f"o{k}" for k in range(n_o)), 0.6, D, within, within & (D <= 0),
        pl, po, normals, grads, methods,
    )  # fmt: skip


def _fixtures(rng, state) -> list[Obstacle]:
    out = []
    for _ in range(int(rng.integers(0, 3))):
        R = pin.Quaternion(rng.normal(size=4)).normalized().matrix()
        centre = state.ee_position + rng.uniform(-0.6, 0.6, 3)
        box = coal.Box(*rng.uniform(0.05, 0.5, 3))
        out.append(Obstacle.from_shape(box, pin.SE3(R, centre), human=False))
    return out


def _same_bits(got, want) -> None:
    """Equal arrays, bit for bit (the sign of a zero and NaN included)."""
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape and got.dtype == want.dtype
    if got.dtype == np.float64:
        got, want = got.view(np.int64), want.view(np.int64)
    np.testing.assert_array_equal(got, want)


def _assert_same(got, want) -> None:
    assert got.rows.kind == want.rows.kind
    assert got.rows.label == want.rows.label
    assert got.rows.pair == want.rows.pair
    for name in ("distance", "A", "b", "soft", "witness"):
        _same_bits(getattr(got.rows, name), getattr(want.rows, name))
    g, w = got.solution, want.solution
    assert (g.status, g.iterations, g.relaxation) == (w.status, w.iterations, w.relaxation)
    for name in ("u", "slack", "active", "bound"):
        _same_bits(getattr(g, name), getattr(w, name))
    _same_bits(got.u, want.u)
    np.testing.assert_allclose(got.rate, want.rate, rtol=0, atol=1e-15)


@pytest.mark.parametrize("seed", range(6))
def test_the_compiled_evasion_tail_equals_the_definitions(seed):
    rng = np.random.default_rng(9000 + seed)
    robot = hrica.load_robot("dia10_left")
    n = robot.nv
    seen_status, seen_kinds = set(), set()
    for t in range(40):
        q = rng.uniform(robot.lower, robot.upper)
        if t % 3 == 0:  # joints within ρ_i of a bound: joint dampers
            j = rng.integers(n, size=3)
            q[j] = np.where(rng.random(3) < 0.5, robot.lower[j], robot.upper[j])
            q[j] += np.where(q[j] == robot.lower[j], 1.0, -1.0) * rng.uniform(0, 0.2, 3)
        state = RobotState(robot, q)
        layer = EvasionLayer(robot, fixtures=_fixtures(rng, state))
        links = layer._obstacle_calc.links
        dist = _distances(rng, links, int(rng.integers(0, 4)), n)
        obstacles = []
        for k in range(dist.distances.shape[1]):
            o = Obstacle.from_shape(coal.Sphere(0.1), pin.SE3.Identity(), label=f"o{k}")
            o.velocity[:] = rng.normal(0, 1, 3)
            obstacles.append(o)
        u_bar = rng.uniform(-1, 1, n) * robot.velocity_limit
        kw = {"stopping": t % 7 == 0}
        if t % 2 and dist.distances.size:
            kw["approach_cap"] = np.where(rng.random(dist.distances.shape) < 0.3, np.inf,
                                          rng.uniform(0, 0.5, dist.distances.shape))  # fmt: skip
        if t % 5 == 1:
            kw["speed_cap"] = rng.uniform(0, 1, n)
        got = layer.compute(state, u_bar, obstacles, dist, **kw)
        # the definition on the same fixture distances (compiled capsule–box distances: with
        # hrica.fast off Coal measures them, to 1e-9 m of these)
        cap, c = kw.get("approach_cap"), kw.get("speed_cap")
        want = layer._composed(state, u_bar, obstacles, dist, cap, c, kw["stopping"])
        _assert_same(got, want)
        with fast.disabled():
            off = layer.compute(state, u_bar, obstacles, dist, **kw)
        np.testing.assert_allclose(off.u, got.u, rtol=0, atol=1e-6)
        seen_status.add(want.solution.status)
        seen_kinds.update(want.rows.kind)
    assert {"optimal", "relaxed"} <= seen_status
    assert {"obstacle", "joint"} <= seen_kinds


def test_the_layers_fused_cap_and_check_give_the_definitions_step():
    """The safety layer's path (the cap max(v_r, 0) made in the kernel, the SSM's check in the
    same call) against the definitions on the same cycle — the cap by ``np.where``, the rows,
    box and QP of ``_composed``, ``SpeedSeparationMonitor.admits`` — over a person walking at
    the arm, cycle by cycle."""
    from hrica.control.avoidance import AvoidanceController
    from hrica.references.sample import ReferenceSample
    from hrica.safety import SafetyLayer, SpeedSeparationMonitor
    from hrica.safety.evasion import scene_fixtures
    from hrica.safety.soak import capsule_obstacle
    from hrica.scene import KeyframedWalk, paper_environment

    robot = hrica.load_robot("dia10_left")
    motion = KeyframedWalk([(0.0, 1.3, 0.6), (1.0, 0.7, 0.6)])
    state = RobotState(robot)
    ref = ReferenceSample(state.ee_position, np.zeros(3), state.ee_quaternion, np.zeros(3))
    mon = SpeedSeparationMonitor(robot)
    layer = SafetyLayer(
        AvoidanceController(robot), ssm=mon,
        evasion=EvasionLayer(robot, fixtures=scene_fixtures(paper_environment())),
    )  # fmt: skip
    checks, rows = set(), 0
    q = robot.q_home.copy()
    for c in range(0, 500, 5):
        t = c * 0.002
        ha, hb = motion.model.segments(motion.pose(t))
        v = np.array([-0.6, 0.0, 0.0])
        obs = [
            capsule_obstacle(ha[k], hb[k], float(motion.model.radii[k]), v) for k in range(len(ha))
        ]
        safe = layer.step(state, ref, obs, t, q=q)
        ev, ssm = safe.evasion, safe.ssm
        assert ev is not None and ssm is not None
        dist = safe.step.field.distances
        cap = np.where(dist.within, np.maximum(ssm.directed_speed, 0.0), np.inf)
        want = layer.evasion._composed(state, ssm.u, obs, dist, cap, None, False)
        if ev.ssm_check == "admissible":
            _assert_same(ev, want)
        assert mon.admits(state, want.u, dist, obs, free_pairs=False) == (
            ev.ssm_check == "admissible"
        )
        checks.add(ev.ssm_check)
        rows += len(want.rows.b)
        q = q + 0.01 * safe.u
    assert "admissible" in checks and rows > 0

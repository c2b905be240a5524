"""The compiled QP path of the safety layer equals its Python definition: DAQP's C entry point
called from Numba (:mod:`hrica.safety._daqp`) gives ``daqp.solve``'s point, exit flag and
iteration count bit for bit; the compiled :meth:`WeightedProjection.solve` (relaxation
included) gives the Python one's solution bit for bit; the SSM's compiled pass (pair table,
link speed rows from the world Jacobian, uniform scale, candidates, report) gives the numpy
definition's command and report to 1e-12 on random scenes."""

from __future__ import annotations

import daqp
import numpy as np
import pytest

import hrica.fast
from hrica.avoidance import LinkDistanceCalculator
from hrica.robots import load_robot
from hrica.safety import SpeedSeparationMonitor, _daqp
from hrica.safety._kernels import KERNELS
from hrica.safety.qp import WeightedProjection
from hrica.safety.soak import capsule_obstacle
from hrica.state import RobotState

pytestmark = pytest.mark.skipif(not KERNELS, reason="numba is not installed")


def test_the_layout_probe_accepts_this_daqp_release():
    assert _daqp.available()


@pytest.mark.parametrize("seed", range(4))
def test_daqp_called_from_numba_equals_daqp_solve_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    settings = _daqp.settings(1e-9)
    flags = set()
    for t in range(150):
        n, m = 8, int(rng.integers(0, 40))
        H = np.diag(rng.uniform(0.5, 2.0, n))
        f = rng.normal(size=n)
        A = rng.normal(size=(m, n))
        b = rng.normal(size=m) - (0.5 if t % 3 == 0 else 0.0)  # some infeasible
        bu = np.concatenate((rng.uniform(0, 2, n), b))
        bl = np.concatenate((-rng.uniform(0, 2, n), np.full(m, -1e30)))
        sense = np.zeros(n + m, dtype=np.int32)
        x0, _, flag0, info = daqp.solve(H, f, A, bu, bl, sense, primal_tol=1e-9)
        x, lam = np.empty(n), np.empty(n + m)
        flag, it = _daqp.quadprog(_daqp.FUNCTION, settings, H, f, A, bu, bl, sense, x, lam)
        assert (flag, it) == (flag0, info["iterations"])
        if flag in (1, 2):
            np.testing.assert_array_equal(x, x0)
        flags.add(flag)
    assert 1 in flags and len(flags) > 1  # optimal and infeasible instances both seen


@pytest.mark.parametrize("seed", range(4))
def test_compiled_projection_equals_the_python_definition(seed):
    rng = np.random.default_rng(100 + seed)
    statuses = set()
    for t in range(150):
        n, m = 8, int(rng.integers(0, 30))
        proj = WeightedProjection(rng.uniform(0.5, 2.0, n))
        u = rng.normal(size=n)
        A = rng.normal(size=(m, n))
        b = rng.normal(size=m) * 0.3 - (1.0 if t % 3 == 0 else 0.0)
        lo, hi = -rng.uniform(0, 1, n), rng.uniform(0, 1, n)
        soft = rng.random(m) < 0.8 if t % 4 else None
        got = proj.solve(u, A, b, lo, hi, soft)
        with hrica.fast.disabled():
            want = proj.solve(u, A, b, lo, hi, soft)
        assert (got.status, got.iterations, got.relaxation) == (
            want.status, want.iterations, want.relaxation,
        )  # fmt: skip
        for g, w in zip(got, want, strict=True):
            if isinstance(w, np.ndarray):
                np.testing.assert_allclose(g, w, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(got.u, want.u)
        np.testing.assert_array_equal(got.active, want.active)
        statuses.add(want.status)
    assert statuses == {"optimal", "relaxed", "failed"}


def test_compiled_ssm_pass_equals_the_numpy_definition():
    rng = np.random.default_rng(7)
    robot = load_robot("dia10_left")
    monitor = SpeedSeparationMonitor(robot)
    calc = LinkDistanceCalculator(robot, 0.6)
    methods = set()
    for _ in range(60):
        state = RobotState(robot, robot.q_home + rng.normal(scale=0.4, size=robot.nq))
        lo, hi = [0.2, -0.5, 0.5], [1.0, 1.0, 1.6]
        obstacles = [
            capsule_obstacle(rng.uniform(lo, hi), rng.uniform(lo, hi), 0.1, rng.normal(size=3))
            for _ in range(int(rng.integers(1, 4)))
        ]
        distances = calc.compute(state, obstacles)
        u = rng.normal(size=robot.nv)
        got = monitor.compute(state, u, distances, obstacles)
        with hrica.fast.disabled():
            want = monitor.compute(state, u, distances, obstacles)
        assert got.method == want.method
        assert got.critical == want.critical
        for name in ("u", "directed_speed", "protective", "allowed", "allowed_speed"):
            g, w = np.asarray(getattr(got, name)), np.asarray(getattr(want, name))
            np.testing.assert_array_equal(np.isfinite(g), np.isfinite(w), err_msg=name)
            ok = np.isfinite(w)
            np.testing.assert_allclose(g[ok], w[ok], rtol=0, atol=1e-12, err_msg=name)
        for name in ("scale", "separation", "protective_distance", "stop_time"):
            assert getattr(got, name) == pytest.approx(getattr(want, name), abs=1e-12)
        methods.add(want.method)
    assert {"directional", "uniform"} <= methods

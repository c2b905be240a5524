"""The fast SSM computes what the first (slow) directional SSM computed.

``_FrozenMonitor`` below is a frozen copy of ``SpeedSeparationMonitor.compute`` and its QP
(``_least_distance``, ``_primal_active_set``) as they were before the speed work (hrica commit
625bb91: one NNLS set-up per stop-time bound, ``np.linalg.solve``, one numpy product per
speed). It lives here, not in the package, as the reference the optimised code is compared
with on random arm configurations, obstacles and commands (every field of the result).

Since issue #12 the monitor's QP is DAQP (a proven dual active-set solver,
:mod:`hrica.safety.qp`) instead of the hand-written NNLS + primal active set. Both end at a KKT
point of the same strictly convex QP, so at the same optimum — but through different
factorizations (DAQP's LDLᵀ updates of the active set with its zero tolerance 1e-11, against
LU of C_W C_Wᵀ): their points differ by round-off, up to 3e-10 rad/s on these instances
(a bound joint sits at 5e-12 instead of exactly 0). So the comparison is split:

* everything but the QP (pairs, stop-time bounds, free-pair scaling, verification, selection,
  the report) against the frozen monitor to 1e-12, the frozen monitor calling the product's
  QP (``qp=project_command``);
* the QP itself: DAQP (the product) and the frozen NNLS + active set agree to 1e-9 and
  DAQP's point passes a KKT certificate (test below). ProxQP is no reference here: its
  "solved" point at ε_abs = 1e-9 was up to 3e-4 rad/s off on these instances, and it called
  one feasible instance (u = 0 is feasible) primal infeasible.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import nnls

import hrica
from hrica.avoidance import LinkDistanceCalculator
from hrica.obstacles import Obstacle
from hrica.safety import SpeedSeparationMonitor
from hrica.safety.ssm import RETREAT_TOLERANCE, STOP_TIME_FRACTIONS

_LOCAL = pin.ReferenceFrame.LOCAL


# ------------------------------------------------------------ the frozen reference
def _ref_least_distance(u_bar, A, b, lo, hi):
    n = u_bar.size
    m = len(A)
    scale = np.sqrt((A * A).sum(axis=1)) if m else np.zeros(0)
    keep = scale > 0
    if not keep.all():
        if np.any(b[~keep] < 0):
            return None
        A, b, scale = A[keep], b[keep], scale[keep]
        m = len(A)
    A = A / scale[:, None]
    b = b / scale
    C = np.empty((m + 2 * n, n))
    C[:m] = A
    C[m : m + n] = np.eye(n)
    C[m + n :] = -np.eye(n)
    e = np.concatenate((b, hi, -lo))
    E = np.empty((n + 1, m + 2 * n))
    E[:n] = -C.T
    E[n] = C @ u_bar - e
    f = np.zeros(n + 1)
    f[n] = 1.0
    try:
        y, _ = nnls(E, f, maxiter=50 * E.shape[1])
    except RuntimeError:
        return None
    r = E @ y
    r[n] -= 1.0
    if not r[n] < -1e-12:
        return None
    u = u_bar - r[:n] / r[n]
    work: list[int] = []
    if float(np.max(C @ u - e)) <= 1e-9:
        rows = np.flatnonzero(y > 0)
        if rows.size:
            step = _ref_min_norm(C[rows], e[rows] - C[rows] @ u)
            if step is not None:
                u = u + step
                work = rows.tolist()
    else:
        if not np.all(e >= 0):
            return u
        cs = C @ u
        grow = cs > 0
        t = float(np.min(e[grow] / cs[grow])) if grow.any() else 1.0
        u = min(max(t, 0.0), 1.0) * u
    return _ref_active_set(C, e, u_bar, u, 3 * len(C) + 10, work)


def _ref_gram_solve(cw, rhs):
    try:
        return np.linalg.solve(cw @ cw.T, rhs)
    except np.linalg.LinAlgError:
        return None


def _ref_min_norm(cw, rhs):
    z = _ref_gram_solve(cw, rhs)
    return None if z is None else cw.T @ z


def _ref_active_set(C, e, u_bar, u, max_iter, work):
    work = list(work)
    at_min = False
    for _ in range(max_iter):
        if not at_min:
            target = u_bar
            if work:
                cw = C[work]
                step = _ref_min_norm(cw, cw @ (u - u_bar))
                target = u_bar + (
                    np.linalg.lstsq(cw, cw @ (u - u_bar), rcond=None)[0] if step is None else step
                )
            p = target - u
            at_min = bool(np.sqrt(p @ p) <= 1e-14 * (1.0 + np.sqrt(u @ u)))
        if at_min:
            if not work:
                return u
            cw = C[work]
            mu = _ref_gram_solve(cw, cw @ (u_bar - u))
            if mu is None:
                mu = np.linalg.lstsq(cw.T, u_bar - u, rcond=None)[0]
            j = int(np.argmin(mu))
            if mu[j] >= -1e-12:
                return u
            work.pop(j)
            at_min = False
            continue
        cp = C @ p
        cp[work] = 0.0
        grow = cp > 1e-9 * np.sqrt(p @ p)
        alpha, block = 1.0, -1
        if grow.any():
            idx = np.flatnonzero(grow)
            ratios = np.maximum(e[idx] - C[idx] @ u, 0.0) / cp[idx]
            k = int(np.argmin(ratios))
            if ratios[k] < 1.0:
                alpha, block = float(ratios[k]), int(idx[k])
        u = u + alpha * p
        if block >= 0:
            work.append(block)
        else:
            at_min = True
    return u


def _ref_allowed_scales(sep, v_h, margin, v_bar, tau, t_r):
    vp = np.maximum(v_bar, 0.0)
    a2 = 0.5 * vp * tau
    a1 = v_h * tau + vp * t_r
    a0 = v_h * t_r + margin - sep
    den = a1 + np.sqrt(np.maximum(a1 * a1 - 4.0 * a2 * a0, 0.0))
    root = np.divide(-2.0 * a0, den, out=np.full(den.shape, np.inf), where=den > 0)
    return np.where(vp > 0, np.where(a0 >= 0, 0.0, root), np.inf)


def _ref_allowed_speed(sep, v_h, margin, t_stop, t_r):
    num = sep - v_h * (t_r + t_stop) - margin
    den = t_r + 0.5 * t_stop
    if den <= 0:
        return np.where(num >= 0, np.inf, 0.0)
    return np.maximum(num / den, 0.0)


def _ref_protective(v_h, margin, v_r, t_s, t_r):
    return v_h * (t_r + t_s) + np.maximum(v_r, 0.0) * (t_r + 0.5 * t_s) + margin


class _FrozenMonitor:
    """The directional ``compute`` of commit 625bb91 (returns the same fields as a tuple)."""

    def __init__(self, monitor: SpeedSeparationMonitor, qp=None) -> None:
        self.m = monitor
        self.qp = _ref_least_distance if qp is None else qp
        self.problems: list = []  # every QP it solved: (ū, A, b, lo, hi)
        self.params = monitor.params
        self.vmax = np.asarray(monitor.robot.velocity_limit, dtype=np.float64)
        self.decel = monitor.deceleration
        self.inv_a = 1.0 / monitor.deceleration

    def tau(self, u):
        return float((np.abs(u) * self.inv_a).max())

    def compute(self, state, u_bar, distances, obstacles):
        u_bar = np.asarray(u_bar, dtype=np.float64)
        pr = self.pairs(state, distances, obstacles)
        tau = self.tau(u_bar)
        t_r = self.params.reaction_time
        allowed = _ref_allowed_scales(
            pr["sep"], pr["v_h"], pr["margin"], self.speeds(pr, u_bar), tau, t_r
        )
        s_star = max(float(min(1.0, allowed.min())), 0.0)
        if s_star >= 1.0:
            return self.result(pr, u_bar, u_bar.copy(), 1.0, allowed, "nominal")
        uniform = s_star * u_bar
        best, best_dist = None, float(np.linalg.norm(uniform - u_bar)) * (1.0 - 1e-9)
        tried = verified = False
        for fraction in STOP_TIME_FRACTIONS:
            t_bound = fraction * tau
            if not t_bound > 0:
                continue
            tried = True
            cand = self.directional(pr, u_bar, t_bound)
            if cand is None:
                continue
            verified = True
            dist = float(np.linalg.norm(cand[0] - u_bar))
            if dist < best_dist:
                best, best_dist = cand, dist
        if best is None:
            method = "fallback" if tried and not verified else "uniform"
            return self.result(pr, u_bar, uniform, s_star, allowed, method)
        return self.result(pr, u_bar, best[0], None, allowed, "directional", best[1])

    def pairs(self, state, distances, obstacles):
        n_o = distances.distances.shape[1]
        v_h, margin = np.empty((1, n_o)), np.empty((1, n_o))
        for k in range(n_o):
            v_h[0, k], margin[0, k] = self.params.obstacle_terms(obstacles[k])
        within = distances.within
        pr = {
            "within": within,
            "sep": np.where(within, distances.distances, distances.eta_lim),
            "v_h": v_h,
            "margin": margin,
            "gradients": distances.gradients,
            "rows": -distances.gradients[within],
            "free": None,
        }
        if not within.all():
            pr["free"] = ~within
            pr["free_links"] = np.flatnonzero(pr["free"].any(axis=1))
            maps, radii = self.m._link_maps(distances)
            joints = [distances.links[i].joint for i in pr["free_links"]]
            J = np.array([pin.getJointJacobian(state.model, state.data, j, _LOCAL) for j in joints])
            pr["jac"], pr["radii"] = maps[pr["free_links"]] @ J, radii[pr["free_links"]]
        return pr

    def speeds(self, pr, u):
        v = -(pr["gradients"] @ u)
        if pr["free"] is not None:
            w = pr["jac"] @ u
            n = np.sqrt((w * w).reshape(-1, 3, 3).sum(axis=2))
            bound = np.zeros(len(v))
            bound[pr["free_links"]] = np.maximum(n[:, 0], n[:, 1]) + n[:, 2] * pr["radii"]
            v = np.where(pr["free"], bound[:, None], v)
        return v

    def directional(self, pr, u_bar, t_bound):
        t_r = self.params.reaction_time
        w = _ref_allowed_speed(pr["sep"], pr["v_h"], pr["margin"], t_bound, t_r)[pr["within"]]
        cap = np.minimum(self.vmax, self.decel * t_bound)
        b = np.maximum(w - RETREAT_TOLERANCE, 0.0)
        self.problems.append((u_bar, pr["rows"], b, -cap, cap))
        u = self.qp(u_bar, pr["rows"], b, -cap, cap)
        if u is None:
            return None
        u = np.clip(u, -cap, cap)
        if pr["free"] is not None:
            s = _ref_allowed_scales(
                pr["sep"], pr["v_h"], pr["margin"], self.speeds(pr, u), self.tau(u), t_r
            )
            sigma = float(s[pr["free"]].min())
            if sigma < 1.0:
                u = max(sigma, 0.0) * (1.0 - 1e-9) * u
        if not (np.abs(u) <= self.vmax).all():
            return None
        v_r = self.speeds(pr, u)
        s_p = _ref_protective(pr["v_h"], pr["margin"], v_r, self.tau(u), t_r)
        return (u, v_r) if ((v_r <= RETREAT_TOLERANCE) | (s_p <= pr["sep"])).all() else None

    def result(self, pr, u_bar, u, scale, allowed, method, v_r=None):
        t_r = self.params.reaction_time
        if v_r is None:
            v_r = self.speeds(pr, u)
        t_s = self.tau(u)
        protective = _ref_protective(pr["v_h"], pr["margin"], v_r, t_s, t_r)
        slack = pr["sep"] - protective
        i, k = np.unravel_index(int(np.argmin(slack)), slack.shape)
        if scale is None:
            nn = float(u_bar @ u_bar)
            scale = 1.0 if nn == 0.0 else float(np.clip((u_bar @ u) / nn, 0.0, 1.0))
        return hrica.safety.SSMResult(
            scale, u, float(pr["sep"].min()), float(protective[i, k]), (int(i), int(k)), v_r,
            protective, allowed, t_s, method,
            _ref_allowed_speed(pr["sep"], pr["v_h"], pr["margin"], t_s, t_r),
        )  # fmt: skip


# ------------------------------------------------------------------- the comparison
def _instances(robot, count, seed):
    """Random configurations near q_home with 1–2 obstacles around a random link (a person,
    a fixture, a moving sensed cloud) and random commands up to θ̇_max."""
    calc = LinkDistanceCalculator(robot)
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = pin.integrate(robot.model, robot.q_home, rng.normal(0, 0.3, robot.nv))
        state = hrica.RobotState(robot, np.clip(q, robot.lower, robot.upper))
        caps = [c for c in state.capsules() if c.joint]
        c = caps[int(rng.integers(len(caps)))]
        centre = (c.a + c.b) / 2 + rng.uniform(-0.1, 0.1, 3) + rng.choice([-1, 1], 3) * 0.15
        human = [True, None][int(rng.integers(2))]
        velocity = rng.normal(0, 0.5, 3) if rng.random() < 0.5 else np.zeros(3)
        obstacles = [
            Obstacle.from_shape(
                coal.Sphere(0.08), pin.SE3(np.eye(3), centre), velocity=velocity, human=human
            )
        ]
        if rng.random() < 0.5:
            cloud = state.ee_position + rng.uniform(0.1, 0.3) + rng.normal(0, 0.05, (60, 3))
            obstacles.append(Obstacle.from_points(cloud, velocity=rng.normal(0, 0.3, 3)))
        u_bar = rng.uniform(0.05, 1.0) * rng.uniform(-1, 1, robot.nv) * robot.velocity_limit
        yield state, u_bar, calc.compute(state, obstacles), obstacles


def _assert_same(r, ref):
    assert r.method == ref.method
    np.testing.assert_allclose(r.u, ref.u, rtol=0, atol=1e-12)
    assert r.scale == pytest.approx(ref.scale, rel=0, abs=1e-12)
    assert r.separation == ref.separation
    assert r.protective_distance == pytest.approx(ref.protective_distance, rel=0, abs=1e-12)
    assert r.critical == ref.critical
    assert r.stop_time == pytest.approx(ref.stop_time, rel=0, abs=1e-15)
    for name in ("directed_speed", "protective", "allowed", "allowed_speed"):
        np.testing.assert_allclose(getattr(r, name), getattr(ref, name), rtol=0, atol=1e-12)


def _product_qp(u_bar, A, b, lo, hi):
    from hrica.exceptions import InvalidParameterError
    from hrica.safety.ssm import project_command

    try:
        return project_command(u_bar, A, b, lo, hi)
    except InvalidParameterError:
        return None


def test_the_fast_monitor_returns_what_the_frozen_slow_monitor_returned(robot):
    ssm = SpeedSeparationMonitor(robot)
    frozen = _FrozenMonitor(ssm, qp=_product_qp)
    methods: dict[str, int] = {}
    for state, u_bar, d, obstacles in _instances(robot, 150, seed=7):
        r = ssm.compute(state, u_bar, d, obstacles)
        _assert_same(r, frozen.compute(state, u_bar, d, obstacles))
        methods[r.method] = methods.get(r.method, 0) + 1
    # the instances exercise the QP, not only the early exit
    assert methods.get("directional", 0) >= 30 and methods.get("nominal", 0) >= 10, methods


def test_the_qp_is_the_frozen_active_set_optimum_and_a_kkt_point(robot):
    """The monitor's QPs on the instances above: DAQP (product) = frozen NNLS + primal
    active set (an independent implementation) to 1e-9, and DAQP's point is a KKT point
    (feasible to 1e-9, and ū − u a non-negative combination of the active rows' normals to
    1e-9)."""
    frozen = _FrozenMonitor(SpeedSeparationMonitor(robot))
    for state, u_bar, d, obstacles in _instances(robot, 150, seed=7):
        frozen.compute(state, u_bar, d, obstacles)
    solved = 0
    for u_bar, A, b, lo, hi in frozen.problems:
        ref = _ref_least_distance(u_bar, A, b, lo, hi)
        u = _product_qp(u_bar, A, b, lo, hi)
        assert (ref is None) == (u is None)
        if u is None:
            continue
        np.testing.assert_allclose(u, ref, rtol=0, atol=1e-9)
        C = np.vstack([A, np.eye(len(u)), -np.eye(len(u))])
        e = np.concatenate([b, hi, -lo])
        assert np.all(C @ u <= e + 1e-9)
        act = np.abs(C @ u - e) <= 1e-9
        if act.any():
            # multipliers μ ≥ 0 with C_actᵀ μ = ū − u (NNLS: the active rows may be dependent)
            _, residual = nnls(C[act].T, u_bar - u)
            assert residual <= 1e-9
        else:
            np.testing.assert_allclose(u, u_bar, rtol=0, atol=1e-12)
        solved += 1
    assert solved >= 30

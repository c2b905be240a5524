"""The compiled per-pair kernels of the SSM and the evasion layer (:mod:`hrica.safety._kernels`;
the evasion tail: ``test_safety_evasion_tail.py``) equal their numpy definitions, on random
pairs (free and within, retreating and approaching, contacts): bit for bit where both do the
same scalar operations; the candidate kernel's matrix product (Numba's ``np.dot``) may differ
from numpy's ``@`` in the last bit (1 ulp seen), so there to 1e-12 relative, with the same
verdict."""

from __future__ import annotations

import numpy as np
import pytest

from hrica.safety import evasion, ssm
from hrica.safety._kernels import KERNELS

pytestmark = pytest.mark.skipif(not KERNELS, reason="numba is not installed")


def _pairs(rng, n_l, n_o, n=8):
    D = rng.uniform(-0.05, 0.6, (n_l, n_o))
    within = rng.random((n_l, n_o)) < 0.6
    normals = rng.normal(size=(n_l, n_o, 3))
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    grads = rng.normal(size=(n_l, n_o, n))
    return D, within, normals, grads


@pytest.mark.parametrize("seed", range(20))
def test_ssm_kernels_equal_their_numpy_definitions(seed):
    rng = np.random.default_rng(seed)
    n_l, n_o = rng.integers(1, 9), rng.integers(1, 17)
    D, within, *_ = _pairs(rng, n_l, n_o)
    vh_o, m_o = rng.uniform(0, 2, n_o), rng.uniform(0, 0.2, n_o)
    want = ssm.pair_terms(D, within, 0.6, vh_o, m_o, 0.104)
    got = KERNELS["pair_terms"](D, within, 0.6, vh_o, m_o, 0.104)
    for w, g in zip(want, got, strict=True):
        np.testing.assert_array_equal(g, w)
    sep, v_h, margin, a0, free_bound, has_free = want
    P, f = sep.size, int(has_free.sum())
    w_vec = rng.normal(0, 0.5, P + 9 * f)
    radii = rng.uniform(0.02, 0.1, f)
    v = ssm.pair_speeds(w_vec, P, free_bound, radii)
    np.testing.assert_array_equal(KERNELS["pair_speeds"](w_vec, P, free_bound, radii), v)
    for tau in (0.0, 0.05, 0.25):
        args = (a0, v_h, v, tau, 0.104)
        np.testing.assert_array_equal(KERNELS["allowed_scales"](*args), ssm.allowed_scales(*args))
        for t_r in (0.104, 0.0):
            args = (sep, v_h, margin, tau, t_r)
            np.testing.assert_array_equal(KERNELS["allowed_speed"](*args), ssm.allowed_speed(*args))
        args = (v_h, margin, v, tau, 0.104)
        np.testing.assert_array_equal(
            KERNELS["protective_distances"](*args), ssm.protective_distances(*args)
        )
        for scale in (0.1, 1.0, 10.0):  # mostly admissible … mostly not
            args = (v_h, margin, v * scale, tau, 0.104, sep + 0.5, 1e-9)
            assert KERNELS["admissible"](*args) == ssm.admissible(*args)


@pytest.mark.parametrize("seed", range(20))
def test_the_candidate_kernel_equals_its_numpy_definition(seed):
    """Clip, free-pair scale and verification of a QP point: the same point, speeds and
    verdict (free pairs binding or not, admissible or not)."""
    rng = np.random.default_rng(200 + seed)
    n_l, n_o, n = rng.integers(1, 8), rng.integers(1, 6), 8
    D, within, *_ = _pairs(rng, n_l, n_o)
    vh_o, m_o = rng.uniform(0, 2, n_o), rng.uniform(0, 0.2, n_o)
    sep, v_h, margin, a0, free_bound, has_free = ssm.pair_terms(D, within, 0.6, vh_o, m_o, 0.1)
    P, f = sep.size, int(has_free.sum())
    stack = rng.normal(0, 0.5, (P + 9 * f, n))
    radii = rng.uniform(0.02, 0.1, f)
    free_idx = np.flatnonzero(~within.ravel())
    cap = rng.uniform(0.1, 2.0, n)
    u = rng.normal(0, 1.5, n) * rng.choice([0.01, 1.0])
    args = (
        u, -cap, cap, stack, P, free_bound, radii, free_idx, a0[free_idx], v_h[free_idx],
        1.0 / rng.uniform(4, 12, n), 0.1, v_h, margin, sep + rng.choice([0.0, 2.0]),
        np.full(n, rng.choice([0.5, 3.0])), 1e-9,
    )  # fmt: skip
    want = ssm.verified_candidate(*args)
    got = KERNELS["verified_candidate"](*args)
    np.testing.assert_allclose(got[0], want[0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got[1], want[1], rtol=1e-12, atol=1e-15)
    assert bool(got[2]) == bool(want[2])


@pytest.mark.parametrize("seed", range(20))
def test_pair_table_kernel_equals_its_numpy_definition(seed):
    """The SSM's per-call table (terms, within and free split, rows, min S): bit for bit."""
    rng = np.random.default_rng(300 + seed)
    n_l, n_o = rng.integers(1, 9), rng.integers(1, 17)
    D, within, _, grads = _pairs(rng, n_l, n_o)
    if seed % 4 == 0:
        within[:] = True  # no free pair
    elif seed % 4 == 1:
        within[:] = False  # all free
    vh_o, m_o = rng.uniform(0, 2, n_o), rng.uniform(0, 0.2, n_o)
    args = (D, within, 0.6, vh_o, m_o, 0.104, grads)
    want = ssm.pair_table(*args)
    got = KERNELS["pair_table"](*args)
    assert len(got) == len(want)
    for w, g in zip(want, got, strict=True):
        assert np.asarray(g).dtype == np.asarray(w).dtype
        np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("seed", range(10))
def test_the_self_bound_kernel_equals_its_definition(seed):
    rng = np.random.default_rng(400 + seed)
    P = rng.normal(0, 0.5, (12, 12))
    gi, gj = rng.integers(0, 12, 30), rng.integers(0, 12, 30)
    reach = rng.uniform(0.0, 1.2, 30)
    for limit in (-0.5, 0.06, 0.3, 2.0):
        args = (P, gi, gj, reach, limit)
        assert KERNELS["self_pairs_near"](*args) == evasion.self_pairs_near(*args)


def test_fixture_prune_is_exact_and_never_hides_a_fixture_row():
    """The compiled exact capsule–box test equals its Python definition, and wherever it says
    "clear" the fixtures' distance calculator (Coal) finds no pair within d_i, so the evasion
    rows are the same as the numpy definitions' — over boxes placed at random around the arm,
    clear and in range."""
    import coal
    import pinocchio as pin

    from hrica import fast
    from hrica.obstacles import Obstacle
    from hrica.robots import load_robot
    from hrica.safety import EvasionLayer
    from hrica.safety._kernels import tail_kernel
    from hrica.safety.evasion import _fixture_boxes
    from hrica.state import RobotState

    robot = load_robot("dia10_left")
    state = RobotState(robot)
    rng = np.random.default_rng(5150)
    clear_count = near_count = 0
    for _ in range(40):
        q = rng.uniform(robot.lower, robot.upper)
        state.update(q)
        fixtures = []
        for _ in range(2):
            R = pin.Quaternion(rng.normal(size=4)).normalized().matrix()
            centre = state.ee_position + rng.uniform(-0.5, 0.5, 3)
            box = coal.Box(*rng.uniform(0.05, 0.6, 3))
            fixtures.append(Obstacle.from_shape(box, pin.SE3(R, centre), human=False))
        layer = EvasionLayer(robot, fixtures=fixtures)
        view = layer._placements(state)
        assert view is not None
        boxes = _fixture_boxes(layer.fixtures)
        limit = layer.params.fixture_influence + 1e-6
        args = (view, layer._cap_geoms, layer._cap_half, layer._cap_radius, *boxes, limit)
        tail_kernel()
        clear = KERNELS["fixtures_clear"](*args)
        assert clear == evasion.fixtures_clear(*args)
        with fast.disabled():  # Coal's distances
            fd = layer._fixture_calc.compute(state, layer.fixtures)
        in_range = bool((fd.within & (fd.distances < layer.params.fixture_influence)).any())
        if clear:
            clear_count += 1
            assert not in_range
        near_count += in_range
        u = np.zeros(robot.nv)
        got = layer.compute(state, u).rows
        with fast.disabled():
            want = layer.compute(state, u).rows
        assert got.kind == want.kind and got.label == want.label
        np.testing.assert_allclose(got.A, want.A, rtol=0, atol=1e-9)
        np.testing.assert_allclose(got.b, want.b, rtol=0, atol=1e-9)
    assert clear_count >= 5 and near_count >= 5  # both sides were exercised


@pytest.mark.parametrize("seed", range(20))
def test_directional_qp_bounds_and_report_kernels_equal_their_definitions(seed):
    """The directional QP's right-hand sides and box, T_s, and the report (S_p, the first
    least-slack pair, v_a(T_s)): bit for bit, ties of the least slack included."""
    rng = np.random.default_rng(500 + seed)
    m, n = rng.integers(0, 12), 8
    sep, v_h, margin = rng.uniform(-0.1, 0.8, m), rng.uniform(0, 2, m), rng.uniform(0, 0.2, m)
    vmax, a = rng.uniform(0.5, 3, n), rng.uniform(2, 12, n)
    for t_bound in (0.0, 0.01, 0.25):
        args = (sep, v_h, margin, t_bound, 0.104, vmax, a, 1e-9)
        for w, g in zip(ssm.qp_bounds(*args), KERNELS["qp_bounds"](*args), strict=True):
            np.testing.assert_array_equal(g, w)
    u = rng.normal(0, 1, n) * rng.choice([0.0, 1.0])
    inv_a = 1.0 / a
    assert KERNELS["stop_time"](u, inv_a) == ssm.stop_time(u, inv_a)
    P = max(int(m), 1)
    sep, v_h, margin = rng.uniform(-0.1, 0.8, P), rng.uniform(0, 2, P), rng.uniform(0, 0.2, P)
    v_r = rng.normal(0, 0.5, P)
    if P > 2 and seed % 2:
        sep[1], v_h[1], margin[1], v_r[1] = sep[2], v_h[2], margin[2], v_r[2]  # a tie
    want = ssm.report(u, inv_a, sep, v_h, margin, v_r, 0.104)
    got = KERNELS["report"](u, inv_a, sep, v_h, margin, v_r, 0.104)
    assert got[0] == want[0] and int(got[2]) == want[2]
    np.testing.assert_array_equal(got[1], want[1])
    np.testing.assert_array_equal(got[3], want[3])


@pytest.mark.parametrize("seed", range(10))
def test_the_joint_box_check_equals_its_definition(seed):
    from hrica.safety import layer

    rng = np.random.default_rng(600 + seed)
    lower, upper = -rng.uniform(1, 3, 8), rng.uniform(1, 3, 8)
    for q in (rng.uniform(lower, upper), rng.uniform(lower - 0.2, upper + 0.2), lower, upper):
        assert KERNELS["in_box"](q, lower, upper) == layer.in_box(q, lower, upper)


@pytest.mark.parametrize("seed", range(10))
def test_the_limit_check_kernel_says_when_limit_command_changes_nothing(seed):
    """The compiled check is True exactly when ``limit_command`` returns the command itself
    (finite, within the speed limits, not leaving the position bounds within Δt)."""
    from hrica.safety import layer

    rng = np.random.default_rng(700 + seed)
    lower, upper = -rng.uniform(1, 3, 8), rng.uniform(1, 3, 8)
    vmax = rng.uniform(0.5, 3, 8)
    seen = set()
    for _ in range(50):
        q = rng.uniform(lower - 0.01, upper + 0.01)
        q[rng.integers(8)] = rng.choice([lower[0], upper[0], 0.0])
        u = rng.normal(0, 1.2, 8) * rng.choice([0.05, 1.0])
        if rng.random() < 0.1:
            u[rng.integers(8)] = np.nan
        args = (u, q, lower, upper, vmax, 0.002, 0.0174)
        want = layer.within_limits(*args)
        assert KERNELS["within_limits"](*args) == want
        seen.add(want)
    assert seen == {True, False}

"""The compiled control cycle (``hrica.control._cycle``) computes what the composed cycle does.

The composed cycle — :class:`LinkDistanceCalculator`, :class:`LinkPotentialField`,
:class:`EndEffectorRepulsion` and :class:`KinematicController` called one after the other, with
:mod:`hrica.fast` on — is the reference here (it is tested against Coal, against the numpy
definitions and against the frozen outputs elsewhere). Every field of every result must agree to
rounding (σ is summed in another order), on scenes where the compiled cycle runs, where it hands
pairs to Coal (contacts, other shapes, a box link) and where it runs the kinematic definition.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

import hrica
from hrica import fast
from hrica.control import AvoidanceController
from hrica.control._cycle import FusedCycle, frame_jacobian
from hrica.exceptions import InvalidObstacleError
from hrica.obstacles import Obstacle
from hrica.references.sample import ReferenceSample

pytestmark = pytest.mark.skipif(not fast.available(), reason="the compiled cycle needs numba")


@pytest.fixture()
def counted(monkeypatch):
    """Counts of the compiled cycle's calls and of those it completed."""
    calls = {"calls": 0, "done": 0}
    step = FusedCycle.step

    def counting(self, *args):
        out = step(self, *args)
        calls["calls"] += 1
        calls["done"] += out is not None
        return out

    monkeypatch.setattr(FusedCycle, "step", counting)
    return calls


def _at(p) -> pin.SE3:
    return pin.SE3(np.eye(3), np.asarray(p, dtype=float))


def _fields(step) -> dict[str, np.ndarray]:
    out = {}
    parts = (
        ("control", step.control),
        ("field", step.field),
        ("repulsion", step.repulsion),
        ("distances", step.field.distances),
    )
    for part, obj in parts:
        for name, value in obj._asdict().items():
            if isinstance(value, np.ndarray) or isinstance(value, (float, int)):
                out[f"{part}.{name}"] = np.asarray(value)
            elif isinstance(value, tuple) and name in ("labels", "links", "skipped"):
                out[f"{part}.{name}"] = value
    return out


def _assert_same(a, b) -> None:
    fa, fb = _fields(a), _fields(b)
    assert fa.keys() == fb.keys()
    for name, x in fa.items():
        y = fb[name]
        if isinstance(x, tuple):
            assert x == y, name
            continue
        assert x.shape == y.shape and x.dtype == y.dtype, name
        if x.dtype.kind in "bU" or x.dtype == np.int64:
            np.testing.assert_array_equal(x, y, err_msg=name)
        else:  # σ reaches 1e6 near η_min: relative; u_null cancels, 1e-12 rad/s absolute
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12, err_msg=name)


def _compare(robot, obstacles, qs, counted, **kw):
    """Step the compiled and the composed controller side by side; returns the counts."""
    fused = AvoidanceController(robot, **kw)
    composed = AvoidanceController(robot, **kw)
    composed._fused = None
    s1, s2 = hrica.RobotState(robot), hrica.RobotState(robot)
    p0, quat = s1.ee_position, s1.ee_quaternion
    for k, q in enumerate(qs):
        s1.update(q)
        s2.update(q)
        ref = ReferenceSample(p0 + 0.02 * np.sin(k), np.full(3, 0.01), quat, np.zeros(3))
        a = fused.step(s1, ref, obstacles)
        b = composed.step(s2, ref, obstacles)
        _assert_same(a, b)
        assert np.isfinite(a.u).all()
    return dict(counted)


def _jitter(robot, steps, rng, scale=0.3):
    s = np.linspace(1.0, -1.0, robot.nq)
    t = np.arange(steps)[:, None]
    q = robot.q_home + scale * np.sin(2 * np.pi * t / steps) * s
    return q + rng.normal(scale=0.02, size=q.shape)


def test_compiled_cycle_equals_the_composed_cycle_on_primitive_shapes(panda, counted):
    rng = np.random.default_rng(7)
    tcp = hrica.RobotState(panda).ee_position
    obstacles = [
        Obstacle.from_shape(coal.Sphere(0.05), _at(tcp + np.array([0.0, 0.36, -0.15]))),
        Obstacle.from_shape(
            coal.Capsule(0.04, 0.3),
            pin.SE3(pin.exp3(rng.normal(size=3)), tcp + np.array([0.3, 0.0, -0.2])),
        ),
        Obstacle.from_shape(
            coal.Box(0.1, 0.2, 0.05),
            pin.SE3(pin.exp3(rng.normal(size=3)), tcp + np.array([0.0, -0.4, 0.0])),
        ),
        Obstacle.from_shape(coal.Cylinder(0.05, 0.2), _at(tcp + np.array([0, 0, 2.5]))),  # pruned
    ]
    counts = _compare(panda, obstacles, _jitter(panda, 30, rng), counted, eta_lim=0.6)
    assert counts["done"] == counts["calls"] == 30


def test_compiled_cycle_hands_contacts_and_other_shapes_to_the_composed_cycle(panda, counted):
    rng = np.random.default_rng(8)
    tcp = hrica.RobotState(panda).ee_position
    obstacles = [
        Obstacle.from_shape(coal.Sphere(0.05), _at(tcp + np.array([0.0, 0.36, -0.15]))),
        Obstacle.from_shape(coal.Ellipsoid(0.05, 0.1, 0.08), _at(tcp + np.array([0.0, 0.0, 0.25]))),
    ]
    counts = _compare(panda, obstacles, _jitter(panda, 10, rng), counted)
    assert counts["calls"] == 10 and counts["done"] == 0  # the ellipsoid is in range
    contact = [Obstacle.from_shape(coal.Sphere(0.1), _at(tcp))]  # the hand inside a ball
    counts = _compare(panda, contact, _jitter(panda, 5, rng, 0.01), counted)
    assert counts["done"] == 0


def test_compiled_cycle_equals_the_composed_cycle_on_sensed_octrees(dia10_left, counted):
    from hrica.bench.avoidance import human_cloud

    rng = np.random.default_rng(9)
    people = [
        Obstacle.from_points(human_cloud(3000, p, rng), 0.02, label=f"person {i}")
        for i, p in enumerate(((1.35, 0.65, 0.0), (0.85, 1.45, 0.0)))
    ]
    e = hrica.RobotState(dia10_left).ee_position
    shapes = [Obstacle.from_shape(coal.Sphere(0.06), _at(e + np.array([0.25, 0.1, 0.0])))]
    counts = _compare(dia10_left, people + shapes, _jitter(dia10_left, 25, rng), counted)
    assert counts["done"] >= 20  # all but contacts


def test_compiled_cycle_equals_the_composed_cycle_without_obstacles_and_on_a_box_link(
    counted,
):
    ur5 = hrica.load_robot("ur5")  # its tool is a box: Coal measures its pairs
    rng = np.random.default_rng(10)
    assert _compare(ur5, [], _jitter(ur5, 5, rng), counted)["done"] == 5
    tool = hrica.RobotState(ur5).ee_position
    near_tool = [Obstacle.from_shape(coal.Sphere(0.05), _at(tool + np.array([0.0, 0.0, 0.3])))]
    _compare(ur5, near_tool, _jitter(ur5, 5, rng, 0.01), counted)


def test_compiled_cycle_runs_the_kinematic_definition_at_a_joint_limit(panda, counted):
    q = panda.q_home.copy()
    q[3] = panda.upper[3]  # at the limit: W = inf, the compiled step refuses
    tcp = hrica.RobotState(panda).ee_position
    obstacles = [Obstacle.from_shape(coal.Sphere(0.05), _at(tcp + np.array([0.0, 0.36, -0.15])))]
    counts = _compare(panda, obstacles, [q, q], counted)
    assert counts["done"] == 2


def test_results_of_one_cycle_are_not_overwritten_by_the_next(panda):
    ctrl = AvoidanceController(panda)
    state = hrica.RobotState(panda)
    tcp = state.ee_position
    obstacles = [Obstacle.from_shape(coal.Sphere(0.05), _at(tcp + np.array([0.0, 0.2, -0.1])))]
    ref = ReferenceSample(tcp, np.zeros(3), state.ee_quaternion, np.zeros(3))
    first = ctrl.step(state, ref, obstacles)
    kept = {k: np.copy(v) for k, v in _fields(first).items() if not isinstance(v, tuple)}
    state.update(panda.q_home + 0.05)
    ctrl.step(state, ref, obstacles)
    for k, v in kept.items():
        np.testing.assert_array_equal(_fields(first)[k], v, err_msg=k)


def test_a_view_into_a_result_keeps_its_memory_from_the_next_cycles(panda):
    """Result memory is written again only when no one holds any of its arrays: a slice of u
    and a reshaped distance array, kept after the step itself is dropped, stay as they were."""
    ctrl = AvoidanceController(panda)
    state = hrica.RobotState(panda)
    tcp = state.ee_position
    obstacles = [Obstacle.from_shape(coal.Sphere(0.05), _at(tcp + np.array([0.0, 0.2, -0.1])))]
    ref = ReferenceSample(tcp + 0.01, np.zeros(3), state.ee_quaternion, np.zeros(3))
    step = ctrl.step(state, ref, obstacles)
    part, dist = step.u[:3], step.field.distances.distances.reshape(-1)
    kept = part.copy(), dist.copy()
    del step
    for k in range(4):
        state.update(panda.q_home + 0.03 * (k + 1))
        ctrl.step(state, ref, obstacles)
    np.testing.assert_array_equal(part, kept[0])
    np.testing.assert_array_equal(dist, kept[1])


def test_result_memory_is_written_again_once_released(panda):
    """The memory of a result no one holds any more serves a later cycle (no allocation per
    cycle in a control loop), and the values there are that cycle's."""
    ctrl = AvoidanceController(panda)
    reference = AvoidanceController(panda)
    reference._fused = None
    state = hrica.RobotState(panda)
    tcp = state.ee_position
    obstacles = [Obstacle.from_shape(coal.Sphere(0.05), _at(tcp + np.array([0.0, 0.2, -0.1])))]
    ref = ReferenceSample(tcp + 0.01, np.zeros(3), state.ee_quaternion, np.zeros(3))
    seen = set()
    for k in range(6):
        state.update(panda.q_home + 0.02 * k)
        step = ctrl.step(state, ref, obstacles)
        seen.add(step.u.__array_interface__["data"][0])
        _assert_same(step, reference.step(state, ref, obstacles))
    assert len(seen) <= 2  # a loop that keeps the last step only needs two


@pytest.mark.parametrize("name", ["panda", "dia10_left", "ur5"])
def test_frame_jacobian_from_the_joint_jacobian_equals_pinocchio(name):
    import numba

    robot = hrica.load_robot(name)
    state = hrica.RobotState(robot)
    calc = hrica.avoidance.LinkDistanceCalculator(robot)
    fid = state.ee_frame_id
    joint = int(robot.model.frames[fid].parentJoint)
    compiled = numba.njit(frame_jacobian)
    rng = np.random.default_rng(11)
    for _ in range(20):
        state.update(robot.random_configuration(rng, margin=0.05))
        want = state.jacobian()
        for fn in (frame_jacobian, compiled):
            got = np.empty((6, robot.nv))
            fn(state.data.J, state.ee_position, calc._support[joint], got)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)


_NAN = float("nan")


@pytest.mark.parametrize(
    "make, mutate, what",
    [
        (lambda: coal.Sphere(0.05), lambda o: setattr(o.geometry, "radius", _NAN), "radius"),
        (lambda: coal.Sphere(0.05), lambda o: setattr(o.geometry, "radius", -1.0), "radius"),
        (
            lambda: coal.Capsule(0.05, 0.2),
            lambda o: setattr(o.geometry, "halfLength", _NAN),
            "half length",
        ),
        (
            lambda: coal.Box(0.1, 0.1, 0.1),
            lambda o: setattr(o.geometry, "halfSide", np.array([0.1, -0.1, 0.1])),
            "half sides",
        ),
        (
            lambda: coal.Sphere(0.05),
            lambda o: o.placement.translation.__setitem__(2, _NAN),
            "placement",
        ),
        (lambda: coal.Sphere(0.05), lambda o: setattr(o, "placement", "here"), "placement"),
        (lambda: coal.Sphere(0.05), lambda o: o.velocity.__setitem__(0, np.inf), "velocity"),
        (lambda: coal.Sphere(0.05), lambda o: setattr(o, "centroid", [0.0, _NAN, 0.0]), "centroid"),
        (lambda: coal.Sphere(0.05), lambda o: setattr(o, "geometry", coal.Sphere(-2.0)), "radius"),
    ],
)
def test_an_obstacle_broken_after_construction_is_refused_by_the_compiled_cycle(
    panda, counted, make, mutate, what
):
    """Issue #14's guarantee on the compiled path: the error names obstacles[k] and what."""
    ctrl = AvoidanceController(panda)
    state = hrica.RobotState(panda)
    tcp = state.ee_position
    ref = ReferenceSample(tcp, np.zeros(3), state.ee_quaternion, np.zeros(3))
    obstacles = [
        Obstacle.from_shape(coal.Sphere(0.05), _at(tcp + np.array([0.0, 0.36, -0.15])), label="ok"),
        Obstacle.from_shape(make(), _at(tcp + np.array([0.0, -0.36, -0.15])), label="bad one"),
    ]
    obstacles[1].velocity = np.zeros(3)
    ctrl.step(state, ref, obstacles)
    assert counted["done"] == 1
    mutate(obstacles[1])
    with pytest.raises(InvalidObstacleError, match=what) as info:
        ctrl.step(state, ref, obstacles)
    assert "obstacles[1]" in str(info.value) and "bad one" in str(info.value)


def test_a_changed_octree_is_refused_by_the_compiled_cycle(dia10_left, counted):
    rng = np.random.default_rng(12)
    ctrl = AvoidanceController(dia10_left)
    state = hrica.RobotState(dia10_left)
    ref = ReferenceSample(state.ee_position, np.zeros(3), state.ee_quaternion, np.zeros(3))
    e = state.ee_position
    obs = Obstacle.from_points(e + np.array([0.3, 0.0, 0.0]) + 0.05 * rng.normal(size=(200, 3)))
    ctrl.step(state, ref, [obs])
    assert counted["done"] == 1
    obs.geometry.setOccupancyThres(0.6)
    with pytest.raises(InvalidObstacleError, match=r"obstacles\[0\].*changed after construction"):
        ctrl.step(state, ref, [obs])
    with pytest.raises(InvalidObstacleError, match=r"obstacles\[1\] must be"):
        ctrl.step(state, ref, [Obstacle.from_shape(coal.Sphere(0.1)), coal.Sphere(0.1)])


def test_compiled_cycle_follows_obstacles_changed_in_place(panda, counted):
    """Placements moved in place or replaced, sizes and vectors changed: each cycle measures
    the obstacles as they are then (the compiled cycle reads them through their memory)."""
    fused, composed = AvoidanceController(panda), AvoidanceController(panda)
    composed._fused = None
    state = hrica.RobotState(panda)
    tcp = state.ee_position
    ref = ReferenceSample(tcp, np.zeros(3), state.ee_quaternion, np.zeros(3))
    ball = Obstacle.from_shape(coal.Sphere(0.05), _at(tcp + np.array([0.0, 0.36, -0.15])))
    bar = Obstacle.from_shape(coal.Capsule(0.03, 0.2), _at(tcp + np.array([0.3, 0.0, 0.0])))
    box = Obstacle.from_shape(coal.Box(0.05, 0.05, 0.05), _at(tcp + np.array([0, -0.3, 0])))
    changes = [
        lambda: setattr(ball.placement, "translation", tcp + np.array([0.0, 0.2, -0.1])),
        lambda: ball.placement.translation.__setitem__(2, tcp[2] - 0.05),
        lambda: setattr(ball, "placement", _at(tcp + np.array([0.1, 0.25, 0.0]))),
        lambda: setattr(ball.geometry, "radius", 0.09),
        lambda: setattr(bar.geometry, "halfLength", 0.05),
        lambda: setattr(box.geometry, "halfSide", np.array([0.06, 0.08, 0.04])),
        lambda: setattr(
            box,
            "placement",
            pin.SE3(pin.exp3(np.array([0.3, 0.2, 0.1])), tcp + np.array([0.0, -0.38, 0.0])),
        ),
        lambda: ball.velocity.__setitem__(0, 0.5),
        lambda: setattr(box, "label", "moved box"),
        lambda: setattr(bar, "centroid", [0.1, 0.2, 0.3]),  # a list: copied each cycle
    ]
    obstacles = [ball, bar, box]
    for change in [lambda: None, *changes]:
        change()
        _assert_same(fused.step(state, ref, obstacles), composed.step(state, ref, obstacles))
    assert counted["done"] == len(changes) + 1
    moved = fused.step(state, ref, [bar, ball])  # another order, fewer obstacles
    _assert_same(moved, composed.step(state, ref, [bar, ball]))


@pytest.mark.parametrize("path", ["compiled", "composed", "coal"])
def test_a_shape_grown_in_place_is_measured_at_its_new_size(panda, path):
    """Sizes are read each cycle, and the box test uses the box of the sizes as they are now
    (``Obstacle.bounds`` was set at construction): a ball grown from 5 cm to 30 cm in place
    comes into range and is measured exactly (brute force over the capsules)."""
    ctrl = AvoidanceController(panda)
    if path == "composed":
        ctrl._fused = None
    state = hrica.RobotState(panda)
    tcp = state.ee_position
    ref = ReferenceSample(tcp, np.zeros(3), state.ee_quaternion, np.zeros(3))
    centre = tcp + np.array([0.8, 0.0, 0.0])  # 0.69 m from the arm at 5 cm, 0.44 m at 30 cm
    ball = Obstacle.from_shape(coal.Sphere(0.05), _at(centre))
    with fast.disabled() if path == "coal" else _nothing():
        assert ctrl.step(state, ref, [ball]).min_distance == np.inf  # out of range
        ball.geometry.radius = 0.3
        got = ctrl.step(state, ref, [ball]).min_distance
    caps = [c for c in state.capsules() if c.joint > 0]
    want = min(
        float(np.linalg.norm(centre - (c.a + np.clip((centre - c.a) @ (c.b - c.a)
              / ((c.b - c.a) @ (c.b - c.a)), 0, 1) * (c.b - c.a)))) - c.radius - 0.3
        for c in caps
    )  # fmt: skip
    assert 0 < want < 0.6
    assert got == pytest.approx(want, abs=1e-9)


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_compiled_eigenvalues_equal_lapack_on_weighted_jacobian_products():
    """σ_min² = λ_min(J W⁻¹ Jᵀ) of the compiled step (Jacobi rotations) equals LAPACK's
    (``dsyev``, the definition's) to rounding, near singularities too."""
    from scipy.linalg import lapack

    from hrica.control._kernels import _eigenvalues

    rng = np.random.default_rng(13)
    for i in range(300):
        J = rng.normal(size=(6, 8))
        if i % 3 == 0:
            J[:, 0] = J[:, 1] * (1 + 1e-4)
        if i % 5 == 0:
            J[5] = J[4] + 1e-7 * rng.normal(size=8)
        A = (J / rng.uniform(1.0, 5.0, 8)) @ J.T
        want = lapack.dsyev(A, compute_v=0)[0]
        got = np.sort(_eigenvalues(A))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-14 * want.max())
    assert np.isnan(_eigenvalues(np.full((6, 6), np.nan))).all()


def test_compiled_cycle_equals_the_numpy_definitions_with_coal(panda):
    """With :mod:`hrica.fast` off every part runs its numpy definition and every pair goes
    through Coal: the compiled cycle gives the same command and terms (closed-form distances
    equal Coal's to 1e-9 m) along the peers bench's circle."""
    from hrica.bench.peers import _Scene

    scene = _Scene()
    in_range = 0
    for eta in (0.1, 0.3, 0.6):
        fused = AvoidanceController(panda, eta_lim=eta, rho=eta)
        plain = AvoidanceController(panda, eta_lim=eta, rho=eta)
        s1, s2 = hrica.RobotState(panda), hrica.RobotState(panda)
        obstacles = scene.obstacles()
        q = scene.q0.copy()
        for k in range(0, 400, 20):
            p_d, v_d = scene.target(k)
            ref = ReferenceSample(p_d, v_d, scene.quat0, np.zeros(3))
            s1.update(q)
            s2.update(q)
            a = fused.step(s1, ref, obstacles)
            with fast.disabled():
                b = plain.step(s2, ref, obstacles)
            da, db = a.field.distances, b.field.distances
            np.testing.assert_array_equal(da.within, db.within)
            np.testing.assert_allclose(da.distances, db.distances, rtol=0, atol=1e-9)
            np.testing.assert_allclose(a.field.sigma, b.field.sigma, rtol=1e-6, atol=1e-9)
            np.testing.assert_allclose(a.repulsion.f_r, b.repulsion.f_r, rtol=0, atol=1e-9)
            np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-9)
            in_range += int(da.within.sum())
            q = q + a.u * 0.04
    assert in_range > 20  # pairs in range were compared, not only free ones

"""Fuzzing the public API: robots, states, references, obstacles, controller steps.

For every input: a HricaError with a message, or a valid, finite result — and an obstacle is
never dropped without a reported reason: an accepted sphere whose true distance to a link
(numpy, point–segment distance minus the radii) is below η_lim is in that link's distances,
with the same value; a mutated one raises at the next step.
"""

from __future__ import annotations

import math

import coal
import numpy as np
import pinocchio as pin
import pytest
from fuzz_support import emit, outcome
from hypothesis import assume, given
from hypothesis import strategies as st

import hrica
from hrica.control.avoidance import AvoidanceController
from hrica.exceptions import InvalidObstacleError
from hrica.obstacles import Obstacle
from hrica.references import ConstantPose, ReferenceSample, WaypointPath

AREAS = ("load_robot", "state", "reference", "obstacle", "controller step", "mutation")

# floats a user may pass: ordinary ones, huge ones, and every special value
ANY_FLOAT = st.one_of(
    st.floats(-3.0, 3.0),
    st.sampled_from([0.0, -0.0, 1e-12, -1e-12, 1e300, -1e300, math.inf, -math.inf, math.nan]),
    st.floats(allow_nan=True, allow_infinity=True),
)
SIZE = st.one_of(
    st.floats(0.01, 0.4), st.sampled_from([0.0, -1.0, -0.1, math.nan, math.inf, 1e-300])
)
POINT = st.lists(ANY_FLOAT, min_size=3, max_size=3)
NEAR = st.lists(st.floats(-0.6, 0.6), min_size=3, max_size=3)  # offsets from the EE [m]


@pytest.fixture(scope="module", autouse=True)
def _tally(request):
    yield
    emit(request, AREAS)


@pytest.fixture(scope="module")
def env(dia10_left):
    ctrl = AvoidanceController(dia10_left)
    state = hrica.RobotState(dia10_left)
    return dia10_left, ctrl, state, state.ee_position.copy()


@given(st.one_of(st.text(max_size=12), st.sampled_from(["", "DIA10", "dia10 ", "pandaa"])))
def test_fuzz_load_robot_refuses_unknown_names_with_the_valid_ones(name):
    assume(name not in hrica.available_robots())
    kind, err = outcome("load_robot", lambda: hrica.load_robot(name))
    assert kind == "UnknownRobotError"
    assert all(n in str(err) for n in hrica.available_robots())


@given(st.one_of(st.lists(ANY_FLOAT, min_size=8, max_size=8), st.lists(ANY_FLOAT, max_size=10)))
def test_fuzz_state_update_gives_a_finite_state_or_a_configuration_error(env, q):
    robot, _, _, _ = env
    state = hrica.RobotState(robot)
    kind, _ = outcome("state", lambda: state.update(q))
    if kind == "ok":
        assert np.isfinite(state.q).all() and np.isfinite(state.jacobian()).all()
    else:
        assert kind == "ConfigurationError"
        np.testing.assert_array_equal(state.q, robot.q_home)  # unchanged


@given(POINT, st.lists(ANY_FLOAT, min_size=4, max_size=4), st.floats(-1e3, 1e3))
def test_fuzz_references_sample_finite_unit_quaternions(p, quat, t):
    def make():
        with _quiet():
            return ConstantPose(p, quaternion=quat).sample(t)

    kind, s = outcome("reference", make)
    if kind == "ok":
        assert isinstance(s, ReferenceSample)
        assert np.isfinite(np.concatenate(s)).all()
        assert abs(np.linalg.norm(s.q_d) - 1.0) < 1e-9


@given(st.lists(POINT, min_size=0, max_size=4), ANY_FLOAT)
def test_fuzz_waypoint_paths_sample_finite_references(points, segment_time):
    kind, ref = outcome("reference", lambda: WaypointPath(points, segment_time))
    if kind == "ok":
        for t in (0.0, 1.7, 1e3):
            s = ref.sample(t)
            assert np.isfinite(np.concatenate(s)).all()


def _shape(kind: str, a: float, b: float, c: float):
    return {
        "sphere": lambda: coal.Sphere(a),
        "box": lambda: coal.Box(a, b, c),
        "capsule": lambda: coal.Capsule(a, b),
        "cylinder": lambda: coal.Cylinder(a, b),
        "ellipsoid": lambda: coal.Ellipsoid(a, b, c),
    }[kind]()


SHAPE = st.tuples(
    st.sampled_from(["sphere", "box", "capsule", "cylinder", "ellipsoid"]), SIZE, SIZE, SIZE
)


@given(SHAPE, POINT, st.booleans())
def test_fuzz_obstacles_are_measurable_or_refused(shape, p, as_se3):
    placement = pin.SE3(np.eye(3), np.array(p, dtype=float)) if as_se3 else p
    kind, obs = outcome("obstacle", lambda: Obstacle.from_shape(_shape(*shape), placement))
    if kind == "ok":
        assert np.isfinite(obs.placement.homogeneous).all() and np.isfinite(obs.centroid).all()
        assert all(v > 0 for v in shape[1:2]) and math.isfinite(shape[1])
    else:
        assert kind == "InvalidObstacleError"


@given(st.lists(st.floats(-10, 10), min_size=0, max_size=60).map(np.array), st.floats(-1, 1))
def test_fuzz_point_obstacles_are_octrees_with_cells_or_refused(flat, resolution):
    pts = flat[: len(flat) // 3 * 3].reshape(-1, 3)
    kind, obs = outcome("obstacle", lambda: Obstacle.from_points(pts, resolution))
    if kind == "ok":
        assert len(obs.geometry.toBoxes()) > 0


def _true_distances(state, links, centre, radius):
    """Link capsule → sphere distances by numpy (independent of Coal), by link name."""
    out = {}
    for cap in state.capsules():
        a, b = np.asarray(cap.a), np.asarray(cap.b)
        ab = b - a
        t = 0.0 if ab @ ab == 0 else float(np.clip((centre - a) @ ab / (ab @ ab), 0.0, 1.0))
        out[cap.name] = float(np.linalg.norm(centre - (a + t * ab))) - cap.radius - radius
    return [out.get(li.name) for li in links]


@given(
    st.lists(st.floats(-1.0, 1.0), min_size=8, max_size=8),
    st.lists(st.tuples(NEAR, SIZE), min_size=0, max_size=3),
    NEAR,
)
def test_fuzz_controller_steps_are_finite_within_limits_and_drop_no_obstacle(env, s, balls, dp):
    robot, ctrl, state, p_home = env
    lo, hi = robot.lower, robot.upper
    q = lo + (np.array(s) + 1.0) / 2.0 * (hi - lo)
    state.update(q)
    ref = ConstantPose(p_home + np.array(dp)).sample(0.0)
    obstacles, refused = [], 0
    for off, r in balls:
        k, o = outcome("obstacle", lambda off=off, r=r: Obstacle.from_shape(
            coal.Sphere(r), pin.SE3(np.eye(3), state.ee_position + np.array(off))))  # fmt: skip
        if k == "ok":
            obstacles.append(o)
        else:
            refused += 1
    kind, step = outcome("controller step", lambda: ctrl.step(state, ref, obstacles))
    assert kind == "ok", step
    u = step.u
    assert np.isfinite(u).all() and (np.abs(u) <= robot.velocity_limit * (1 + 1e-9)).all()
    dist = step.field.distances
    assert dist.labels == tuple(o.label for o in obstacles)  # every obstacle measured
    assert dist.distances.shape == (len(dist.links), len(obstacles))
    for k, o in enumerate(obstacles):
        truth = _true_distances(state, dist.links, o.placement.translation, o.geometry.radius)
        for i, d in enumerate(truth):
            if d is None:
                continue
            if d < dist.eta_lim - 1e-6:
                assert dist.within[i, k], (dist.links[i].name, d)
                assert abs(dist.distances[i, k] - d) < 1e-6
            elif d > dist.eta_lim + 1e-6:
                assert not dist.within[i, k]


BAD_MUTATIONS = {
    "radius nan": lambda o: setattr(o.geometry, "radius", math.nan),
    "radius < 0": lambda o: setattr(o.geometry, "radius", -0.5),
    "radius inf": lambda o: setattr(o.geometry, "radius", math.inf),
    "placement nan": lambda o: o.placement.translation.__setitem__(2, math.nan),
    "new placement inf": lambda o: setattr(
        o, "placement", pin.SE3(np.eye(3), np.array([math.inf, 0.0, 0.0]))
    ),
    "velocity nan": lambda o: o.velocity.__setitem__(0, math.nan),
    "centroid list": lambda o: setattr(o, "centroid", ["a", 1, 2]),
    "new geometry": lambda o: setattr(o, "geometry", coal.Sphere(-2.0)),
}


@given(st.sampled_from(sorted(BAD_MUTATIONS)), NEAR, st.integers(0, 2))
def test_fuzz_a_mutated_obstacle_raises_at_the_next_step_never_vanishes(env, which, off, pos):
    robot, ctrl, state, p_home = env
    state.update(robot.q_home)
    ref = ConstantPose(p_home).sample(0.0)
    at = pin.SE3(np.eye(3), p_home + np.array(off))
    obs = [Obstacle.from_shape(coal.Sphere(0.1), at, label=f"o{j}") for j in range(3)]
    for o in obs:
        o.velocity = np.zeros(3)
    ctrl.step(state, ref, obs)
    BAD_MUTATIONS[which](obs[pos])
    kind, err = outcome("mutation", lambda: ctrl.step(state, ref, obs))
    assert kind == "InvalidObstacleError"
    assert f"obstacles[{pos}]" in str(err) and f"o{pos}" in str(err)
    assert isinstance(err, InvalidObstacleError)


WRONG = st.sampled_from(["robot", "None", "array", "int", "constant pose", "string", "path"])


def _wrong(what: str, robot, p):
    return {
        "robot": robot,
        "None": None,
        "array": robot.q_home,
        "int": 3,
        "constant pose": ConstantPose(p),
        "string": "state",
        "path": WaypointPath([p, p + 0.1]),
    }[what]


@given(WRONG, WRONG, st.booleans())
def test_fuzz_wrong_argument_kinds_get_an_error_that_says_what_to_pass(env, a, b, kinematic):
    robot, ctrl, state, p_home = env
    state.update(robot.q_home)
    good_ref = ConstantPose(p_home).sample(0.0)
    step = ctrl.kinematic.step if kinematic else ctrl.step
    for args in ((_wrong(a, robot, p_home), good_ref), (state, _wrong(b, robot, p_home))):
        kind, err = outcome("controller step", lambda args=args: step(*args))
        assert kind in ("ArgumentTypeError", "InvalidParameterError"), err
        assert "RobotState" in str(err) or "ReferenceSample" in str(err)


class _quiet:
    """Silence the normalisation warning of non-unit quaternions (it is not an error)."""

    def __enter__(self):
        import warnings

        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("ignore", UserWarning)

    def __exit__(self, *exc):
        self._w.__exit__(*exc)

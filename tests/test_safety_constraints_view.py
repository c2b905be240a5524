"""The live view of the evasion layer's constraints (issue #12, item 6) draws exactly the
layer's active pairs, at their witness points, and the tool's deviation from its reference.

* a person walking at a still link (the damper binds) plus a random walk of configurations:
  the rows drawn at ``slack_range=0`` are the QP's active pair rows, no more, no less; every
  drawn segment joins points on the two bodies at the row's distance (checked against the
  capsule geometry, independently of the witness computation); the active rows are red;
* in MeshCat (a real server, drawing in this process): the segments sent to
  ``constraints/pairs`` are those of the picture, the tool segment joins p and p_d, and hiding
  or removing the picture deletes the objects.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

from hrica.exceptions import InvalidParameterError
from hrica.obstacles import Obstacle
from hrica.safety import EvasionLayer
from hrica.safety.evasion import scene_fixtures
from hrica.scene import paper_environment
from hrica.state import RobotState
from hrica.viz import LiveView
from hrica.viz.constraints import constraint_picture, constraint_segments


@pytest.fixture(scope="module")
def scenes(dia10_left):
    """Evasion results where dampers bind: people walking at links, random configurations."""
    robot = dia10_left
    layer = EvasionLayer(robot, fixtures=scene_fixtures(paper_environment()))
    rng = np.random.default_rng(11)
    out = []
    for _ in range(12):
        q = np.clip(
            robot.q_home + rng.uniform(-0.3, 0.3, robot.nq), robot.lower + 0.05, robot.upper - 0.05
        )
        state = RobotState(robot, q)
        caps = state.capsules()
        people = []
        cap = caps[rng.integers(len(caps))]
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        centre = 0.5 * (cap.a + cap.b) + n * (cap.radius + 0.1 + rng.uniform(0.1, 0.3))
        people.append(
            Obstacle.from_shape(
                coal.Sphere(0.1), pin.SE3(np.eye(3), centre), velocity=-0.5 * n, human=True
            )
        )
        u_bar = rng.normal(0, 0.3, robot.nv)
        out.append((state, people, layer.compute(state, u_bar, people)))
    return out


def test_the_drawn_pairs_are_the_active_rows_of_the_layer(scenes):
    drawn_any = 0
    for state, people, res in scenes:
        pic = constraint_picture(res, slack_range=0.0)
        pair_rows = np.array([k != "joint" for k in res.rows.kind], dtype=bool)
        if res.solution.status == "optimal":  # the QP's own active set
            np.testing.assert_array_equal(pic.rows, np.flatnonzero(res.active & pair_rows))
        else:  # relaxed: the rows at the bound the QP enforced, b + λ* max(−b, 0)
            lam, b = res.solution.relaxation, res.rows.b
            b_lam = np.where(res.rows.soft, b + lam * np.maximum(-b, 0.0), b)
            tight = np.abs(res.rows.A @ res.u - b_lam) <= 1e-9
            np.testing.assert_array_equal(pic.rows, np.flatnonzero(tight & pair_rows))
        assert pic.active.all() and np.all(pic.slack <= 1e-9)
        drawn_any += len(pic.rows)
        # each segment joins the two bodies at the row's distance (independent geometry)
        caps = {c.name: c for c in state.capsules()}
        for j, row in enumerate(pic.rows):
            d = res.rows.distance[row]
            p, o = pic.link_points[j], pic.other_points[j]
            assert np.linalg.norm(p - o) == pytest.approx(abs(d), abs=1e-6)  # or the depth
            if pic.kind[j] == "obstacle":
                link, k = res.rows.pair[row]
                cap = caps[res.distances.links[link].name]
                person = people[k].placement.translation
                assert np.linalg.norm(o - person) == pytest.approx(0.1, abs=1e-6)
                ab = cap.b - cap.a
                t = np.clip((p - cap.a) @ ab / (ab @ ab), 0.0, 1.0)
                assert np.linalg.norm(p - (cap.a + t * ab)) == pytest.approx(cap.radius, abs=1e-6)
        seg, rgb = constraint_segments(pic)
        assert seg.shape == (2 * len(pic.rows), 3)
        np.testing.assert_array_equal(rgb, np.tile([1.0, 0.0, 0.0], (len(seg), 1)))
    assert drawn_any >= 5  # the scenes do bind
    assert sum(r.solution.status == "optimal" for *_, r in scenes) >= 6


def test_a_slack_range_adds_the_near_rows_coloured_by_slack(scenes):
    for _, _, res in scenes:
        wide = constraint_picture(res, slack_range=0.2)
        tight = constraint_picture(res, slack_range=0.0)
        assert set(tight.rows) <= set(wide.rows)
        slack = res.rows.b - res.rate
        for j, row in enumerate(wide.rows):
            if res.solution.status == "optimal":
                assert wide.active[j] == res.active[row]
            assert slack[row] <= 0.2 + 1e-12 or wide.active[j]
        _, rgb = constraint_segments(wide)
        green = rgb[::2, 1]  # more slack, more green
        order = np.argsort(wide.slack)
        assert np.all(np.diff(green[order]) >= -1e-12)


def test_meshcat_gets_the_pictures_segments_and_the_tools_deviation(scenes, dia10_left):
    state, _, res = next(s for s in scenes if constraint_picture(s[2], slack_range=0).active.any())
    p = state.ee_position
    ref = p + np.array([0.0, 0.1, 0.05])
    pic = constraint_picture(res, p, ref)
    assert pic.deviation == pytest.approx(np.sqrt(0.0125))
    view = LiveView(dia10_left, background=False)
    sent = {}
    original = view._set_segments

    def spy(path, points, colours):
        sent[path] = (np.array(points), np.array(colours))
        original(path, points, colours)

    view._set_segments = spy
    try:
        assert view.update(state.q, constraints=pic, force=True)
        seg, rgb = constraint_segments(pic)
        np.testing.assert_array_equal(sent["constraints/pairs"][0], seg)
        np.testing.assert_array_equal(sent["constraints/pairs"][1], rgb)
        np.testing.assert_array_equal(sent["constraints/tool"][0], np.stack([p, ref]))
        drawn = view.drawn_paths()
        assert {"constraints/pairs", "constraints/tool", "constraints/active/geom"} <= set(drawn)
        view.set_visible("constraints", False)
        # a picture without binding rows and without a tool removes the objects
        empty = pic._replace(
            rows=pic.rows[:0], kind=(), label=(), link_points=np.zeros((0, 3)),
            other_points=np.zeros((0, 3)), slack=np.zeros(0), active=np.zeros(0, bool),
            tool=None, reference=None,
        )  # fmt: skip
        view.show_constraints(empty)
        assert not {"constraints/pairs", "constraints/tool"} & set(view.drawn_paths())
        with pytest.raises(InvalidParameterError, match="EvasionResult"):
            constraint_picture(object())
    finally:
        view.close()

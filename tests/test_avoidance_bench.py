"""The avoidance benchmark keeps its JSON contract and measures the same cycle for all variants."""

from __future__ import annotations

import json

import numpy as np
import pytest

import hrica
from hrica.bench.avoidance import (
    _ckdtree_distances,
    format_avoidance_table,
    human_cloud,
    run_avoidance_bench,
)
from hrica.obstacles import Obstacle
from hrica.robots.capsules import segment_of

pytest.importorskip("scipy")


def test_bench_returns_the_issue_json_contract():
    r = run_avoidance_bench(
        repeats=3, points=3000, scaling_points=(3000, 6000), scaling_obstacles=(1, 2)
    )
    a = r["avoidance"]
    for v in ("exact", "spheres", "ckdtree", "coal_unseeded", "exact_coal"):
        assert a[v]["median_us"] > 0 and a[v]["p99_us"] >= a[v]["median_us"]
    assert a["ratio_ckdtree_over_exact"] == pytest.approx(
        a["ckdtree"]["median_us"] / a["exact"]["median_us"]
    )
    assert a["ratio_spheres_over_exact"] > 0
    assert [row["points"] for row in a["scaling_points"]] == [3000, 6000]
    assert [row["obstacles"] for row in a["scaling_obstacles"]] == [1, 2]
    # interleaved rounds: every variant timed in each round, with the machine reference
    for v in ("exact", "spheres", "ckdtree", "coal_unseeded", "reference_update"):
        assert len(a[v]["round_medians_us"]) == 3 and min(a[v]["round_medians_us"]) > 0
    assert a["meets_targets"]["exact_median"] == (a["exact"]["median_us"] <= 150.0)
    assert a["meets_targets"]["exact_p99"] == (a["exact"]["p99_us"] <= 600.0)
    assert a["meets_targets"]["faster_than_ckdtree"] == (a["ratio_ckdtree_over_exact"] > 1)
    assert a["meets_targets"]["ckdtree_over_exact"] == (a["ratio_ckdtree_over_exact"] >= 15)
    assert a["meets_targets"]["obstacles_5_over_1"] is None  # counts 1 and 2 only
    assert a["ratio_coal_over_exact"] == pytest.approx(
        a["exact_coal"]["median_us"] / a["exact"]["median_us"]
    )
    json.dumps(r)  # serialisable
    table = format_avoidance_table(r)
    assert "ckdtree" in table and "targets:" in table and "per round" in table


def test_ckdtree_baseline_is_the_exact_capsule_distance_over_the_points():
    from scipy.spatial import cKDTree

    from hrica.avoidance import LinkDistanceCalculator

    robot = hrica.load_robot("dia10_left")
    state = hrica.RobotState(robot)
    pts = human_cloud(6000, (1.2, 0.7, 0.0), np.random.default_rng(0))
    obs = Obstacle.from_points(pts, 0.02)
    calc = LinkDistanceCalculator(robot, 0.6)
    geoms = [robot.collision_model.geometryObjects[li.geometry].geometry for li in calc.links]
    out = _ckdtree_distances(state, calc.links, geoms, [cKDTree(pts)], [obs], 0.6)
    checked = 0
    for i, li in enumerate(calc.links):
        a, b, r = segment_of(geoms[i], state.geometry_placement(li.geometry))
        ab = b - a
        t = np.clip((pts - a) @ ab / (ab @ ab), 0.0, 1.0)
        brute = np.linalg.norm(pts - (a + t[:, None] * ab), axis=1).min() - r
        if brute < 0.6:
            assert out.distances[i, 0] == pytest.approx(brute, abs=1e-12)
            checked += 1
        else:
            assert not out.within[i, 0]
    assert checked >= 1


def test_human_cloud_lies_on_the_body_capsules():
    pts = human_cloud(1200, (0.0, 0.0, 0.0), np.random.default_rng(1))
    assert pts.shape == (1200, 3)
    assert pts[:, 2].min() > 0.0 and pts[:, 2].max() < 1.85
    with pytest.raises(hrica.InvalidParameterError):
        human_cloud(2, (0.0, 0.0, 0.0), np.random.default_rng(1))

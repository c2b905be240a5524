"""The peers benchmark runs the issue's scene and, with mink installed, the same Panda."""

from __future__ import annotations

import json

import numpy as np
import pytest

import hrica
from hrica.bench.peers import _mjcf, _Scene, format_peers_table, run_peers_bench


def test_peers_bench_json_contract():
    r = run_peers_bench(steps=6, warmup=2, rounds=2, etas=(0.1, 0.6))
    p = r["peers"]
    for key in ("0.1", "0.6"):
        row = p[key]
        assert 0 < row["median_us"] <= row["p99_us"]
        assert row["tracking_error_m"]["max"] >= row["tracking_error_m"]["median"] >= 0
        assert 0 < row["min_distance_m"] < 1.0
        assert len(row["round_medians_us"]) == 2
        ev = row["evade"]  # the same controller followed by hrica.safety.EvasionLayer
        assert 0 < ev["median_us"] <= ev["p99_us"] and 0 < ev["min_distance_m"] < 1.0
        assert row["ratio_evade_over_hrica"] == pytest.approx(ev["median_us"] / row["median_us"])
        if "mink" in row:
            assert row["ratio_hrica_over_mink"] == pytest.approx(
                row["median_us"] / row["mink"]["median_us"]
            )
            assert row["ratio_evade_over_mink"] == pytest.approx(
                ev["median_us"] / row["mink"]["median_us"]
            )
    assert p["reference_update"]["median_us"] > 0
    assert p["0.1"]["target_median_us"] == 50.0 and p["0.6"]["target_median_us"] == 80.0
    json.dumps(r)
    assert "peers scene" in format_peers_table(r)


def test_scene_is_the_issue_scene():
    scene = _Scene()
    np.testing.assert_allclose(scene.centres[0] - scene.p0, [0.0, 0.36, -0.15])
    np.testing.assert_allclose(scene.centres[1] - scene.p0, [0.0, -0.36, -0.15])
    p, v = scene.target(0)
    np.testing.assert_allclose(p, scene.p0)  # starts on the circle, at the start TCP
    np.testing.assert_allclose(scene.target(1000)[0], p, atol=1e-12)  # period 2 s at 500 Hz
    assert np.linalg.norm(scene.target(500)[0] - p) == pytest.approx(0.3)  # diameter 0.3 m
    assert np.linalg.norm(v) == pytest.approx(0.15 * np.pi)


def test_mujoco_model_is_the_same_panda():
    """TCP and capsule placements of the generated MJCF equal Pinocchio's at random θ."""
    mujoco = pytest.importorskip("mujoco")
    scene = _Scene()
    xml, movable = _mjcf(scene.robot, scene.centres)
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    assert len(movable) == 12
    rng = np.random.default_rng(0)
    state = hrica.RobotState(scene.robot)
    for _ in range(5):
        q = scene.robot.random_configuration(rng, margin=0.1)
        state.update(q)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(data.site("tcp").xpos, state.ee_position, atol=1e-12)
        for cap in state.capsules():
            g = data.geom(cap.name)
            mid = 0.5 * (cap.a + cap.b)
            np.testing.assert_allclose(g.xpos, mid, atol=1e-12)
            axis = g.xmat.reshape(3, 3)[:, 2]
            d = cap.b - cap.a
            if np.linalg.norm(d) > 0:
                assert abs(abs(axis @ d) - np.linalg.norm(d)) < 1e-12

"""The remote experiment's sensing worker renders the local run's frames, compiled."""

from __future__ import annotations

import copy

import numpy as np

import hrica
from hrica.experiments import ExperimentConfig, experiment_start
from hrica.experiments._capsule_cast import cast_capsules
from hrica.experiments.run import experiment_scenario
from hrica.experiments.sensing_worker import WorkerRig
from hrica.scene import (
    HUMAN,
    ROBOT,
    KinectNoise,
    Scene,
    SceneCapsule,
    SyntheticCameras,
    camera_preset,
    raycast,
)


def _assert_same_image(x, y) -> None:
    hit = np.isfinite(x.depth)
    np.testing.assert_array_equal(hit, np.isfinite(y.depth))
    np.testing.assert_allclose(y.depth[hit], x.depth[hit], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(y.labels, x.labels)
    np.testing.assert_array_equal(y.primitive, x.primitive)
    np.testing.assert_allclose(y.cos_incidence, x.cos_incidence, rtol=0, atol=1e-9)


def test_compiled_capsule_cast_equals_raycast_of_the_same_capsules_over_the_room():
    scenario = experiment_scenario(
        ExperimentConfig(1, duration_s=1.0), hrica.load_robot("dia10_left")
    )
    camera = scenario.camera()
    room = raycast(camera, list(scenario.fixtures))
    rng = np.random.default_rng(7)
    a = rng.uniform((0.0, -1.0, 0.2), (1.5, 1.0, 1.8), size=(30, 3))
    b = a + rng.normal(scale=0.3, size=(30, 3))
    b[0] = a[0]  # a sphere
    a[1], b[1] = camera.pose.translation + 0.1, camera.pose.translation - 0.3  # at the camera
    a[2] = b[2] = camera.pose.translation - 5.0 * camera.pose.rotation[:, 2]  # behind it
    r = rng.uniform(0.03, 0.2, size=30)
    labels = np.where(np.arange(30) % 2, ROBOT, HUMAN).astype(np.uint8)
    capsules = [SceneCapsule(a[k], b[k], float(r[k]), f"c{k}", int(labels[k])) for k in range(30)]
    got = cast_capsules(camera, a, b, r, labels, room)
    _assert_same_image(raycast(camera, capsules, room), got)
    assert (got.primitive < 30).sum() > 1000 and (got.primitive >= 30).sum() > 1000


def test_worker_rig_renders_the_local_frames_noise_included():
    config = ExperimentConfig(1, duration_s=1.0)
    robot = hrica.load_robot("dia10_left")
    scenario = experiment_scenario(config, robot)
    q0 = experiment_start(1, robot)
    front = scenario.camera()
    scene = Scene(robot, scenario.fixtures, scenario.people)
    for cameras, offsets in (([front], None), ([front, camera_preset("side")], [0.0, 0.004])):
        rig = SyntheticCameras(cameras, KinectNoise(), seed=3, offsets=offsets)
        worker = WorkerRig(copy.deepcopy(rig))  # its own noise streams, in the same state
        for t in np.arange(0.5, 6.0, 1.1):  # the operator walks in, the robot moves
            q = q0 + 0.3 * np.sin(2.0 * t)
            want, got = rig.render(scene, t, q), worker.render(scene, t, q)
            for x, y in zip(want, got, strict=True):
                np.testing.assert_array_equal(y.depth, x.depth)  # noisy, quantised
                np.testing.assert_array_equal(y.labels, x.labels)
                hit = np.isfinite(x.depth_true)
                np.testing.assert_allclose(y.depth_true[hit], x.depth_true[hit], atol=1e-9)
                assert y.stamp == x.stamp and np.array_equal(y.q, x.q)
        assert (want[0].labels == HUMAN).sum() > 500 and (want[0].labels == ROBOT).sum() > 500

"""The velocity of a cluster's near part (issue #12): a hand reaching for the arm from a
standing body approaches at the hand's speed, though the body's centroid hardly moves."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import hrica
from hrica.exceptions import InvalidParameterError
from hrica.perception import CentroidTracker, DepthCamera, Perception, Workspace
from hrica.runner.profiles import NEAR_RADIUS_M, near_radius
from hrica.scene import HUMAN, Box, KinectNoise, Scene, SyntheticKinect

DT = 1 / 30
HAND_SPEED = 0.3  # [m/s], along −x: toward the left arm's wrist (x ≈ 0.66 m at q_home)


@pytest.fixture(scope="module")
def rig():
    robot = hrica.load_robot("dia10_left")
    cam = DepthCamera.kinect_v1("320x240").aimed([1.2, 2.6, 1.9], [1.0, 0.5, 1.1])
    ws = Workspace(np.array([1.0, 0.5, 1.0]), 2.0, floor_z=0.05)
    return robot, cam, ws


def _reach(robot, t, speed=HAND_SPEED):
    """A standing body (box) with a forearm and a hand (boxes) stretching toward the arm."""
    x = 1.2 - speed * t  # the hand's front face [m]
    body = Box.from_bounds([1.25, 0.35, 0.3], [1.55, 0.85, 1.6], "body", HUMAN)
    arm = Box.from_bounds([x, 0.57, 1.27], [1.25, 0.65, 1.33], "forearm", HUMAN)
    hand = Box.from_bounds([x - 0.1, 0.55, 1.25], [x, 0.67, 1.35], "hand", HUMAN)
    return Scene(robot, [body, arm, hand])


def _velocities(rig, noise, speed, frames):
    """Per frame the velocity of the largest obstacle without (centroid) and with the near
    part, both pipelines on the same frames; eta_lim 1.2 m keeps the whole body in view."""
    robot, cam, ws = rig
    kin = SyntheticKinect(cam, noise)
    pipes = [Perception(robot, cam, eta_lim=1.2, workspace=ws, near_radius=r)
             for r in (None, NEAR_RADIUS_M)]  # fmt: skip
    out = []
    for k in range(frames):
        f = kin.render(_reach(robot, k * DT, speed), k * DT)
        res = [p.process(f.depth, k * DT, f.q) for p in pipes]
        assert all(len(r.obstacles) == 1 for r in res) or noise.enabled
        out.append([r.obstacles[0].velocity for r in res])
    return np.array(out[1:])  # (frames − 1, 2, 3): the first frame has no velocity


def test_near_part_approaches_at_the_hands_speed_where_the_centroid_does_not(rig):
    v = _velocities(rig, KinectNoise.off(), HAND_SPEED, 8)
    centroid, near = -v[:, 0, 0], -v[:, 1, 0]  # the approach along −x
    assert np.all(np.abs(centroid) < 0.05)  # the body's ≈ 10,000 points dominate
    assert np.mean(near) == pytest.approx(HAND_SPEED, rel=0.15)
    assert np.all(near > 0.5 * HAND_SPEED)  # each frame (pixel steps of ≈ 1 cm at 2 m)
    # across the approach the centroid's velocity is kept
    np.testing.assert_allclose(v[:, 1, 1:], v[:, 0, 1:], atol=0.1 * HAND_SPEED)


def test_near_part_of_a_static_cluster_under_kinect_noise_adds_little_approach(rig):
    v = _velocities(rig, KinectNoise(), 0.0, 16)
    extra = np.linalg.norm(v[:, 1] - v[:, 0], axis=1)
    assert np.max(extra) < 0.06 and np.mean(extra) < 0.02


def test_tracker_near_part_only_adds_approach_along_the_direction_to_the_robot():
    c0, m0 = np.array([[1.0, 0.0, 1.0]]), np.array([[0.6, 0.0, 1.2]])
    toward = np.array([[-1.0, 0.0, 0.0]])
    v_c = np.array([0.0, 0.2, 0.0])  # the body drifts sideways
    for v_near, expected in [
        ([-0.5, 0.4, 0.1], [-0.5, 0.2, 0.0]),  # approaching: its approach, the body's drift
        ([0.5, 0.0, 0.0], [0.0, 0.2, 0.0]),  # receding: the centroid's velocity
    ]:
        tr = CentroidTracker()
        tr.update(c0, 0.0, (m0, toward))
        v, _ = tr.update(c0 + v_c * DT, DT, (m0 + np.array(v_near) * DT, toward))
        np.testing.assert_allclose(v[0], expected, atol=1e-9)


def test_tracker_near_part_that_jumps_falls_back_to_the_centroid():
    tr = CentroidTracker(near_max_speed=2.0)
    c0, toward = np.array([[1.0, 0.0, 1.0]]), np.array([[-1.0, 0.0, 0.0]])
    tr.update(c0, 0.0, (np.array([[0.6, 0.0, 1.2]]), toward))
    jump = np.array([[0.6 - 2.1 * DT, 0.0, 1.2]])  # faster than 2 m/s: another part in front
    v, _ = tr.update(c0 + np.array([0.1 * DT, 0, 0]), DT, (jump, toward))
    np.testing.assert_allclose(v[0], [0.1, 0.0, 0.0], atol=1e-9)
    v, _ = tr.update(c0, 2 * DT, (np.full((1, 3), np.nan), np.full((1, 3), np.nan)))
    np.testing.assert_allclose(v[0], [-0.1, 0.0, 0.0], atol=1e-9)  # no near part: centroid


def test_bad_near_arguments_raise(rig):
    robot, cam, _ = rig
    with pytest.raises(InvalidParameterError, match="near_radius"):
        Perception(robot, cam, near_radius=0.0)
    with pytest.raises(InvalidParameterError, match="near_max_speed"):
        CentroidTracker(near_max_speed=-1.0)
    with pytest.raises(InvalidParameterError, match="2 centroids"):
        CentroidTracker().update(np.zeros((1, 3)), 0.0, (np.zeros((2, 3)), np.zeros((2, 3))))


def test_only_the_ssm_and_evade_profiles_use_the_near_part():
    assert near_radius("off") is None and near_radius("watchdog") is None
    assert near_radius("ssm") == near_radius("evade") == NEAR_RADIUS_M


@pytest.mark.parametrize("frames", [1, 3])
def test_tracker_near_baseline_of_j_frames_divides_the_jitter_by_j(frames):
    """m_k = m_0 + s k Δt n̂ ± δ (alternating): the j-frame difference errs by 2δ/(j Δt)."""
    speed, jitter = 0.3, 0.004
    toward = np.array([[-1.0, 0.0, 0.0]])
    tr = CentroidTracker(near_frames=frames)
    c0, m0 = np.array([[1.0, 0.0, 1.0]]), np.array([0.6, 0.0, 1.2])
    for k in range(6):
        m = m0 + (speed * k * DT + (-1) ** k * jitter) * toward[0]
        v, _ = tr.update(c0, k * DT, (m[None], toward))
    # k = 5 and j odd: the jitter of m_5 − m_{5−j} is −2δ along n̂
    assert -v[0, 0] == pytest.approx(speed - 2 * jitter / (frames * DT), abs=1e-9)


def test_a_front_band_split_in_two_far_parts_gives_the_bands_centroid_not_nan(rig):
    """Two clumps at the same clearance, far apart: no point lies within the near radius of
    the band's mean f, so the near part is the band itself (its centroid f), finite."""
    robot, cam, ws = rig
    pipe = Perception(robot, cam, eta_lim=1.2, workspace=ws, near_radius=NEAR_RADIUS_M)
    q = robot.q_home
    rng = np.random.default_rng(7)
    cand = ws.centre + rng.uniform(-1.0, 1.0, (20000, 3))
    c = pipe._clearance_bound(cand, q, 2.0)
    ring = cand[(c > 0.5) & (c < 0.505)]
    far = np.linalg.norm(ring - ring[0], axis=1)
    a, b = ring[0], ring[np.argmax(far)]
    assert np.linalg.norm(a - b) > 4 * NEAR_RADIUS_M
    cloud = np.array([a, b])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m, _ = pipe._near_centroids([cloud], np.zeros(2, np.int8), [np.arange(2)], q)
    np.testing.assert_allclose(m[0], (a + b) / 2)

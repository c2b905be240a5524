"""The articulated human and its scripted motions."""

from __future__ import annotations

import numpy as np
import pytest

from hrica.exceptions import ConfigurationError, InvalidParameterError
from hrica.scene import (
    HUMAN_SEGMENTS,
    HumanPose,
    ReachArm,
    WalkToward,
    human_model,
    standing_placement,
)


@pytest.fixture(scope="module")
def model():
    return human_model()


def _extent(caps):
    lo = np.min([np.minimum(c.a, c.b) - c.radius for c in caps], axis=0)
    hi = np.max([np.maximum(c.a, c.b) + c.radius for c in caps], axis=0)
    return lo, hi


def test_standing_person_has_feet_on_the_floor_and_adult_size(model):
    assert model.nq == 36 and len(HUMAN_SEGMENTS) == 16
    caps = model.capsules(HumanPose(standing_placement(1.0, 2.0, 0.0), np.zeros(36)))
    lo, hi = _extent(caps)
    assert lo[2] == pytest.approx(0.0, abs=1e-9)
    assert 1.7 < hi[2] < 1.85
    assert 0.4 < hi[1] - lo[1] < 0.7  # shoulder / arm width
    left = next(c for c in caps if c.name == "left_upper_arm")
    right = next(c for c in caps if c.name == "right_upper_arm")
    assert left.a[1] > 2.0 > right.a[1]  # left is +y of a person facing +x


def test_placement_moves_and_turns_the_body_rigidly(model):
    q = model.configuration(right_shoulder_Z=1.0, left_knee_Z=0.5)
    a0, b0 = model.segments(HumanPose(standing_placement(0, 0, 0), q))
    M = standing_placement(1.5, -0.5, 0.7)
    a1, b1 = model.segments(HumanPose(M, q))
    np.testing.assert_allclose(a1, a0 @ M.rotation.T + M.translation, atol=1e-12)
    np.testing.assert_allclose(b1, b0 @ M.rotation.T + M.translation, atol=1e-12)


def test_shoulder_flexion_raises_the_arm_forward(model):
    down = model.capsules(HumanPose(standing_placement(0, 0, 0), np.zeros(36)))
    up = model.capsules(
        HumanPose(standing_placement(0, 0, 0), model.configuration(right_shoulder_Z=np.pi / 2))
    )
    hand_down = next(c for c in down if c.name == "right_hand").b
    hand_up = next(c for c in up if c.name == "right_hand").b
    assert hand_up[0] > 0.5 and abs(hand_up[2] - 1.38) < 0.1 and hand_down[2] < 0.8


def test_bad_human_inputs_raise(model):
    with pytest.raises(InvalidParameterError, match="valid"):
        model.configuration(tail_Z=1.0)
    with pytest.raises(ConfigurationError):
        model.segments(HumanPose(standing_placement(0, 0, 0), np.zeros(5)))


def test_walk_toward_reaches_the_working_area_and_walks_back():
    w = WalkToward()
    start, stop = np.array([2.2, 2.0]), np.array([1.1, 0.35])
    kf = w.keyframes
    x, y, yaw, speed, _ = w.floor_state(kf[1].t + 2.0)  # heading blend is over
    np.testing.assert_allclose([x, y], stop)
    assert speed == 0.0
    assert yaw == pytest.approx(np.arctan2(-0.35, -1.1), abs=1e-9)  # facing the robot
    x, y, *_ = w.floor_state(w.duration + 1)
    np.testing.assert_allclose([x, y], start)
    assert 2.5 < np.linalg.norm(start) < 3.5
    # the closest point of the body to the base comes ≈ 1 m from it
    caps = w.capsules(kf[1].t + 2.0)
    closest = min(min(np.linalg.norm(c.a[:2]), np.linalg.norm(c.b[:2])) - c.radius for c in caps)
    assert 0.8 < closest < 1.1


def test_segment_velocities_match_the_walking_speed():
    w = WalkToward(speed=0.8)
    t_mid = (w.keyframes[0].t + w.keyframes[1].t) / 2
    v = w.centre_velocity(t_mid)
    *_, s0, _ = w.floor_state(t_mid)
    direction = np.array([1.1 - 2.2, 0.35 - 2.0])
    direction /= np.linalg.norm(direction)
    # smoothstep peak speed is 1.5 × the mean; limbs swing, the centre follows the path
    assert s0 == pytest.approx(1.2, rel=1e-6)
    np.testing.assert_allclose(v[:2] @ direction, 1.2, rtol=0.1)
    # velocities are derivatives of the capsule end points
    h = 1e-4
    a1, _ = w.model.segments(w.pose(t_mid + h))
    a0, _ = w.model.segments(w.pose(t_mid - h))
    np.testing.assert_allclose(w.velocities(t_mid).a, (a1 - a0) / (2 * h), atol=1e-3)


def test_reach_arm_moves_the_hand_toward_the_robot():
    m = ReachArm(position=(1.25, 0.45), period=4.0)
    hand = lambda t: next(c for c in m.capsules(t) if c.name == "right_hand").b  # noqa: E731
    rest, reach = hand(0.0), hand(1.6)
    # toward the robot's vertical axis, up to the height of its arm (1.2–1.4 m)
    assert np.hypot(*reach[:2]) < np.hypot(*rest[:2]) - 0.5
    assert rest[2] < 0.8 and 1.2 < reach[2] < 1.45
    assert m.reach(1.6) == 1.0 and m.reach(3.5) == 0.0


def test_bad_keyframes_raise():
    with pytest.raises(InvalidParameterError, match="speed"):
        WalkToward(speed=-1)
    with pytest.raises(InvalidParameterError):
        ReachArm(arm="middle")
    from hrica.scene import KeyframedWalk

    with pytest.raises(InvalidParameterError, match="increase"):
        KeyframedWalk([(0.0, 0.0, 0.0), (0.0, 1.0, 1.0)])

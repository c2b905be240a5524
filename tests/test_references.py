"""Reference generators: smoothness, waypoints, validation."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import hrica
from hrica.references import ConstantPose, WaypointPath, rectangle_waypoints


def test_waypoint_path_is_smooth_with_no_velocity_jumps():
    corners = rectangle_waypoints([0.8, 0.5, 1.2], 0.3, 0.2)
    path = WaypointPath(corners, 2.0)
    t = np.arange(0, 20, 1e-3)
    s = [path.sample(x) for x in t]
    p = np.array([x.p_d for x in s])
    v = np.array([x.pdot_d for x in s])
    np.testing.assert_allclose(np.gradient(p, t, axis=0)[1:-1], v[1:-1], atol=2e-4)
    assert np.abs(np.diff(v, axis=0)).max() < 1e-3  # continuous velocity
    for k, c in enumerate(corners):  # passes every corner at rest
        smp = path.sample(2.0 * k)
        np.testing.assert_allclose(smp.p_d, c, atol=1e-12)
        np.testing.assert_allclose(smp.pdot_d, 0, atol=1e-12)
    np.testing.assert_allclose(path.sample(8.0).p_d, corners[0], atol=1e-12)  # loops


def test_rectangle_has_the_requested_size():
    c = rectangle_waypoints([0, 0, 0], 0.3, 0.2, "yz")
    assert np.ptp(c[:, 1]) == pytest.approx(0.3)
    assert np.ptp(c[:, 2]) == pytest.approx(0.2)
    assert np.ptp(c[:, 0]) == 0


def test_non_unit_quaternion_is_normalised_with_a_warning():
    with pytest.warns(UserWarning, match="normalised"):
        ref = ConstantPose([0, 0, 1], quaternion=[2.0, 0, 0, 0])
    np.testing.assert_allclose(ref.sample(0).q_d, [1, 0, 0, 0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ConstantPose([0, 0, 1], quaternion=[1.0, 0, 0, 0])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"position": [np.nan, 0, 0]},
        {"position": [0, 0, 1], "quaternion": [0, 0, 0, 0]},
        {"position": [0, 0, 1], "rotation": np.diag([1.0, 1.0, -1.0])},
        {"position": [0, 0, 1], "quaternion": [1, np.inf, 0, 0]},
    ],
)
def test_invalid_references_raise_our_error(kwargs):
    with pytest.raises(hrica.InvalidReferenceError):
        ConstantPose(**kwargs)

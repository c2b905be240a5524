"""Segment–segment distances against dense sampling and Coal."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin

from hrica.geometry import capsule_distances, segment_distances


def _brute(a1, b1, a2, b2, n=400):
    s = np.linspace(0, 1, n)[:, None]
    p = a1 + s * (b1 - a1)
    q = a2 + s * (b2 - a2)
    return np.min(np.linalg.norm(p[:, None] - q[None], axis=-1))


def test_segment_distance_matches_dense_sampling(rng):
    for _ in range(30):
        a1, b1, a2, b2 = rng.normal(size=(4, 3))
        d = segment_distances(a1, b1, a2, b2).distance
        assert d <= _brute(a1, b1, a2, b2) + 1e-12
        assert d >= _brute(a1, b1, a2, b2) - 5e-3


def test_degenerate_and_parallel_segments():
    z = np.zeros(3)
    assert segment_distances(z, z, [1, 0, 0], [1, 0, 0]).distance == 1.0
    d = segment_distances([0, 0, 0], [1, 0, 0], [0.5, 1, 0], [2, 1, 0]).distance
    assert np.isclose(d, 1.0)
    d = segment_distances([0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]).distance
    assert np.isclose(d, 1.0)


def test_capsule_distance_matches_coal(rng):
    for _ in range(20):
        a1, b1, a2, b2 = rng.normal(size=(4, 3))
        r1, r2 = rng.uniform(0.01, 0.2, 2)
        shapes = []
        for a, b, r in ((a1, b1, r1), (a2, b2, r2)):
            d = b - a
            L = np.linalg.norm(d)
            R = pin.Quaternion.FromTwoVectors(np.array([0, 0, 1.0]), d / L).matrix()
            shapes.append((coal.Capsule(r, L), pin.SE3(R, (a + b) / 2)))
        res = coal.DistanceResult()
        ref = coal.distance(shapes[0][0], shapes[0][1], shapes[1][0], shapes[1][1],
                            coal.DistanceRequest(), res)  # fmt: skip
        ours = capsule_distances(a1, b1, r1, a2, b2, r2)
        if ref > 0:
            assert np.isclose(ours, ref, atol=1e-6)
        else:
            assert ours <= 1e-9


def test_broadcasting_over_pairs(rng):
    a1, b1 = rng.normal(size=(2, 5, 1, 3))
    a2, b2 = rng.normal(size=(2, 1, 7, 3))
    d = segment_distances(a1, b1, a2, b2).distance
    assert d.shape == (5, 7)
    assert np.isclose(d[2, 3], segment_distances(a1[2, 0], b1[2, 0], a2[0, 3], b2[0, 3]).distance)

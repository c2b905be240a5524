"""link_spheres against the paper's steps 3–5."""

from __future__ import annotations

import numpy as np
import pytest

from hrica.exceptions import InvalidParameterError
from hrica.perception import link_spheres


@pytest.mark.parametrize("lam", [1, 2, 5, 8])
def test_centres_radius_and_spacing_follow_steps_3_to_5(lam):
    a, b, r = np.array([0.1, 0.2, 1.2]), np.array([0.5, 0.4, 1.0]), 0.08
    ls = link_spheres(a, b, r, lam)
    ell = np.linalg.norm(b - a)
    d = ell / lam  # step 3: d = ℓ/λ
    assert ls.spacing == pytest.approx(d)
    assert len(ls.centres) == round(ell / d) + 1  # n_p = ℓ/d + 1
    np.testing.assert_allclose(ls.centres[0], a)  # joints are centres (step 4)
    np.testing.assert_allclose(ls.centres[-1], b)
    np.testing.assert_allclose(np.linalg.norm(np.diff(ls.centres, axis=0), axis=1), d)
    assert ls.radius**2 == pytest.approx((d / 2) ** 2 + r**2)  # step 5


def test_spheres_cover_the_link_cylinder():
    a, b, r = np.zeros(3), np.array([0.0, 0.0, 0.6]), 0.1
    ls = link_spheres(a, b, r, 3)
    rng = np.random.default_rng(0)
    s, phi = rng.uniform(0, 1, 5000), rng.uniform(0, 2 * np.pi, 5000)
    rho = r * np.sqrt(rng.uniform(0, 1, 5000))
    p = np.column_stack([rho * np.cos(phi), rho * np.sin(phi), 0.6 * s])
    d = np.linalg.norm(p[:, None, :] - ls.centres[None], axis=2).min(axis=1)
    assert np.all(d <= ls.radius + 1e-12)


def test_bad_arguments_raise():
    with pytest.raises(InvalidParameterError):
        link_spheres(np.zeros(3), np.ones(3), 0.1, 0)
    with pytest.raises(InvalidParameterError):
        link_spheres(np.zeros(3), np.ones(3), -0.1, 2)
    ls = link_spheres(np.zeros(3), np.zeros(3), 0.1, 3)
    assert len(ls.centres) == 1 and ls.radius == 0.1

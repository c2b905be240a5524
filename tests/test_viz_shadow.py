"""The shadow volume in the live view (issue 13, item 3): a closed surface of the cells."""

from __future__ import annotations

import numpy as np
import pytest

from hrica.exceptions import InvalidParameterError
from hrica.viz import LAYERS, LiveView, shadow_mesh

RES = 0.02


def _cells(rng) -> np.ndarray:
    k = np.stack(np.meshgrid(*[np.arange(9)] * 3, indexing="ij"), -1).reshape(-1, 3)
    return k[(np.linalg.norm(k - 4, axis=1) < 4) & (rng.random(len(k)) > 0.2)]


@pytest.mark.parametrize("seed", range(3))
def test_the_shadow_surface_encloses_exactly_the_cells_and_shows_only_their_free_faces(seed):
    rng = np.random.default_rng(seed)
    cells = _cells(rng) + np.array([40, -7, 50])
    # several points per cell, anywhere inside it
    pts = (np.repeat(cells, 3, axis=0) + rng.uniform(0.01, 0.99, (3 * len(cells), 3))) * RES
    mesh = shadow_mesh(pts, RES)
    have = {tuple(c) for c in cells}
    exposed = sum(
        tuple(c + d) not in have
        for c in cells
        for d in np.vstack([np.eye(3, dtype=int), -np.eye(3, dtype=int)])
    )
    assert len(mesh.faces) == 2 * exposed  # two triangles per free face, none inside
    v = mesh.vertices[mesh.faces]  # (F, 3, 3)
    volume = np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0
    np.testing.assert_allclose(volume, len(cells) * RES**3, rtol=1e-9)  # closed, outward
    assert np.all(mesh.colours == mesh.colours[0])


def test_an_empty_shadow_is_an_empty_mesh_and_bad_input_raises():
    assert len(shadow_mesh(np.zeros((0, 3)), RES).faces) == 0
    with pytest.raises(InvalidParameterError, match="finite"):
        shadow_mesh(np.full((2, 3), np.nan), RES)
    with pytest.raises(InvalidParameterError, match="resolution"):
        shadow_mesh(np.zeros((1, 3)), 0.0)


def test_the_live_view_draws_and_clears_the_shadow_layer(robot):
    assert "shadow" in LAYERS
    view = LiveView(robot, background=False)
    try:
        cells = _cells(np.random.default_rng(0)) + np.array([50, 30, 55])
        view.update(robot.q_home, shadow=((cells + 0.5) * RES, RES), force=True)
        assert "shadow/geom" in view.drawn_paths()
        view.set_visible("shadow", False)
        view.show_shadow(np.zeros((0, 3)), RES)
        assert "shadow/geom" not in view.drawn_paths()
    finally:
        view.close()

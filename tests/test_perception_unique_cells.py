"""``unique_cells``: numpy's row-wise unique through one int64 key per cell."""

import numpy as np
import pytest

from hrica.perception.shadow import unique_cells


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_unique_cells_equals_numpy_row_unique_with_first_indices(seed):
    rng = np.random.default_rng(seed)
    cells = rng.integers(-40, 40, size=(3000, 3)) * np.array([1, 3, 1])
    cells = np.concatenate([cells, cells[::7]])  # repeats, not adjacent
    u, first = unique_cells(cells, return_index=True)
    ref_u, ref_first = np.unique(cells, axis=0, return_index=True)
    np.testing.assert_array_equal(u, ref_u)
    np.testing.assert_array_equal(first, ref_first)
    np.testing.assert_array_equal(unique_cells(cells), ref_u)


def test_unique_cells_of_a_span_that_would_overflow_the_key_and_of_none():
    cells = np.array([[0, 0, 0], [2**40, -(2**40), 5], [0, 0, 0], [2**40, -(2**40), 5]])
    np.testing.assert_array_equal(unique_cells(cells), np.unique(cells, axis=0))
    assert unique_cells(np.zeros((0, 3), dtype=np.int64)).shape == (0, 3)

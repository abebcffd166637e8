"""The one grid convention: 28 x 20 cells, x forward [-0.7, 0.7], y left [-0.5, 0.5]."""

import numpy as np

from omnistair.grid import GRID, NX, NY, RESOLUTION


def test_grid_numbers():
  assert (NX, NY, RESOLUTION) == (28, 20, 0.05)
  assert GRID.shape == (28, 20)
  assert np.isclose(GRID.x_max, 0.7) and np.isclose(GRID.y_max, 0.5)


def test_cell_centres_at_half_cell_offsets():
  xs, ys = GRID.x_centers(), GRID.y_centers()
  assert np.isclose(xs[0], -0.675) and np.isclose(xs[-1], 0.675)
  assert np.isclose(ys[0], -0.475) and np.isclose(ys[-1], 0.475)
  c = GRID.centers_xy()
  assert c.shape == (28, 20, 2)
  assert np.allclose(c[3, 7], [xs[3], ys[7]])


def test_cell_index_round_trips_and_rejects_outside():
  c = GRID.centers_xy().reshape(-1, 2)
  i, j, inside = GRID.cell_index(c[:, 0], c[:, 1])
  assert inside.all()
  assert np.array_equal(i * NY + j, np.arange(NX * NY))
  _, _, inside = GRID.cell_index(np.array([-0.7001, 0.7001, 0.0, 0.0]), np.array([0.0, 0.0, -0.5001, 0.5001]))
  assert not inside.any()

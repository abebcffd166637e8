"""Hand-made level tables for omnistair.perception.cell_statistics.top_levels (the `top` statistic's tests)."""

import numpy as np

from omnistair.perception import cell_statistics


def levels(cells, n):
  """lv [n, n, 4, 6], nlv [n, n] from {(i, j): [(height, x, y, count, quadrants), ...]} (lowest first; every level
  1 cm thick)."""
  lv = np.zeros((n, n, 4, cell_statistics.LEVEL_FIELDS))
  nlv = np.zeros((n, n), np.int64)
  for (i, j), rows in cells.items():
    lv[i, j, :len(rows)] = [r + (0.01,) for r in rows]
    nlv[i, j] = len(rows)
  return lv, nlv


def top_height(supported, every, i=None, j=None, n=5):
  """The 'top' reading of cell (i, j) (default: the centre cell) of an n x n grid of 0.05 m cells from (0, 0)."""
  i = n // 2 if i is None else i
  j = n // 2 if j is None else j
  return cell_statistics.top_levels(*levels(supported, n), *levels(every, n), 0.0, 0.0, 0.05, 0.03)[i, j, 0]

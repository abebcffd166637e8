"""The one local-map grid convention used everywhere in omnistair.

Perception output = policy input = reconstruction input/output:

* 28 x 20 cells at 0.05 m, covering x (forward) in [-0.7, 0.7] m and y (left) in [-0.5, 0.5] m
  of the foot frame F (see :mod:`omnistair.perception.frames`).
* Arrays are indexed ``map[i, j]`` with ``i`` along +x (row 0 is the rearmost row, x = -0.675 m)
  and ``j`` along +y (column 0 is the rightmost column, y = -0.475 m).
* Cell centres sit at half-cell offsets: ``x_i = -0.7 + (i + 0.5) * 0.05``.
* Heights are metres relative to the foot frame origin (the support surface under the base).

This module imports numpy only and is safe for the onboard runtime.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GridSpec:
  """Geometry of a robot-centric 2.5D grid."""

  nx: int = 28
  ny: int = 20
  resolution: float = 0.05
  x_min: float = -0.7
  y_min: float = -0.5

  @property
  def shape(self) -> tuple[int, int]:
    return (self.nx, self.ny)

  @property
  def x_max(self) -> float:
    return self.x_min + self.nx * self.resolution

  @property
  def y_max(self) -> float:
    return self.y_min + self.ny * self.resolution

  def x_centers(self) -> np.ndarray:
    """Cell-centre x coordinates, [NX]."""
    return self.x_min + (np.arange(self.nx) + 0.5) * self.resolution

  def y_centers(self) -> np.ndarray:
    """Cell-centre y coordinates, [NY]."""
    return self.y_min + (np.arange(self.ny) + 0.5) * self.resolution

  def centers_xy(self) -> np.ndarray:
    """Cell-centre coordinates as an [NX, NY, 2] array of (x, y)."""
    xx, yy = np.meshgrid(self.x_centers(), self.y_centers(), indexing="ij")
    return np.stack([xx, yy], axis=-1)

  def cell_index(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cell indices (i, j) of points and a mask of the points that fall inside the grid.

    Cells are half-open intervals [min, max); a point within floating-point rounding of the
    outer boundary may fall on either side.
    """
    fi = np.floor((np.asarray(x) - self.x_min) / self.resolution)
    fj = np.floor((np.asarray(y) - self.y_min) / self.resolution)
    inside = (fi >= 0) & (fi < self.nx) & (fj >= 0) & (fj < self.ny)
    i = np.where(inside, fi, 0).astype(np.int64)
    j = np.where(inside, fj, 0).astype(np.int64)
    return i, j, inside


GRID = GridSpec()
"""The project-wide 28 x 20 grid of 0.05 m cells over 1.4 m x 1.0 m."""

NX, NY = GRID.nx, GRID.ny
RESOLUTION = GRID.resolution

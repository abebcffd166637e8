"""Floating surfaces read through: a table top or a rail over the floor reads the floor beneath it.

The numba kernel :func:`drop_floating` (compiled once, cached on disk, GIL released), run by
:func:`omnistair.perception.rasterize.rasterize` after the 'top' statistic when
``RollingMapCfg.floating_step`` > 0: a flood fill of the levels the robot can step onto from where it stands
(docs/perception.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit

FLOATING_SEED_RADIUS = 0.3
"""m; :func:`drop_floating` starts from the measured cells within this of the foot-frame origin."""


@njit(cache=True, nogil=True)
def _surface(level, reading, gap):  # pragma: no cover - compiled
  """Whether a level is a surface one can step across: the cell's reading, or flat (a height span of at most
  2 ``gap``) with at least 3 points in at least 2 quadrants. A table leg or a wall face is not."""
  if abs(level[0] - reading) <= gap:
    return True
  quads = int(level[4])
  nq = (quads & 1) + ((quads >> 1) & 1) + ((quads >> 2) & 1) + ((quads >> 3) & 1)
  return level[5] <= 2 * gap and level[3] >= 3 and nq >= 2


@njit(cache=True, nogil=True)
def drop_floating(read, lv_all, nlv_all, x_min, y_min, res, max_step, gap, seed_radius):  # pragma: no cover
  """Read the surface beneath a floating one: in place on ``read`` [nx, ny, 3] (height, x, y per cell).

  Every level of every cell (``lv_all``, ``cell_statistics.split_levels`` of all its points) is reachable or not: the
  levels within ``max_step`` of 0 of the cells within ``seed_radius`` of the foot-frame origin are (the
  robot stands there), and so is a level within ``max_step`` of a reachable level of a 4-neighbour (an
  unmeasured cell passes on the heights it is entered at). A cell whose reading is not reachable but whose
  next level down is, more than ``max_step`` lower with no return in between, reads that level: air under
  a surface the robot cannot step onto, a table top or a rail over the floor. The bars of a grated tread
  are reached from the treads below them even where a cell reads the floor through them; a box or a
  wall has a face under its edge. Nothing changes when no seed cell is measured. Returns the number of
  cells changed.
  """
  nx, ny = nlv_all.shape
  nl_max = lv_all.shape[2]
  reach = np.zeros((nx, ny, nl_max), np.bool_)
  passed = np.empty((nx, ny, 4))  # the heights an unmeasured cell was entered at (at most 4)
  npassed = np.zeros((nx, ny), np.int64)
  cap = nx * ny * (nl_max + 4)
  qi = np.empty(cap, np.int64)
  qj = np.empty(cap, np.int64)
  qh = np.empty(cap)
  head = 0
  tail = 0
  r2 = seed_radius * seed_radius
  for i in range(nx):
    cx = x_min + (i + 0.5) * res
    for j in range(ny):
      cy = y_min + (j + 0.5) * res
      if cx * cx + cy * cy > r2:
        continue
      for k in range(nlv_all[i, j]):
        if abs(lv_all[i, j, k, 0]) <= max_step:
          reach[i, j, k] = True
          qi[tail], qj[tail], qh[tail] = i, j, lv_all[i, j, k, 0]
          tail += 1
  if tail == 0:
    return 0
  while head < tail:
    i, j, h = qi[head], qj[head], qh[head]
    head += 1
    for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
      a = i + di
      b = j + dj
      if a < 0 or a >= nx or b < 0 or b >= ny:
        continue
      if nlv_all[a, b] == 0:
        seen = False
        for q in range(npassed[a, b]):
          seen = seen or abs(passed[a, b, q] - h) <= gap
        if not seen and npassed[a, b] < 4:
          passed[a, b, npassed[a, b]] = h
          npassed[a, b] += 1
          qi[tail], qj[tail], qh[tail] = a, b, h
          tail += 1
        continue
      for k in range(nlv_all[a, b]):
        step_ok = abs(lv_all[a, b, k, 0] - h) <= max_step
        if not reach[a, b, k] and step_ok and _surface(lv_all[a, b, k], read[a, b, 0], gap):
          reach[a, b, k] = True
          qi[tail], qj[tail], qh[tail] = a, b, lv_all[a, b, k, 0]
          tail += 1
  changed = 0
  for i in range(nx):
    for j in range(ny):
      h = read[i, j, 0]
      reading_reached = False
      below = -1
      for k in range(nlv_all[i, j]):
        lk = lv_all[i, j, k, 0]
        if abs(lk - h) <= gap:
          reading_reached = reading_reached or reach[i, j, k]
        elif lk < h:
          below = k  # levels come lowest first: the last one below is the next one down
      if nlv_all[i, j] == 0 or reading_reached or below < 0:
        continue
      if h - lv_all[i, j, below, 0] > max_step and reach[i, j, below]:
        read[i, j, 0] = lv_all[i, j, below, 0]
        read[i, j, 1] = lv_all[i, j, below, 1]
        read[i, j, 2] = lv_all[i, j, below, 2]
        changed += 1
  return changed

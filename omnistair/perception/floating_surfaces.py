"""Floating surfaces read through: a table top or a rail over the floor reads the floor beneath it, or nothing.

The numba kernel :func:`drop_floating` (compiled once, cached on disk, GIL released), run by
:func:`omnistair.perception.rasterize.rasterize` after the 'top' statistic when
``RollingMapCfg.floating_step`` > 0: a flood fill of the levels the robot can step onto from where it stands
(docs/perception.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit

FLOATING_SEED_RADIUS = 0.3
"""m; :func:`drop_floating` starts from the measured cells within this of the foot-frame origin (within twice,
three times ... this while none of those gives a seed: the sensor has not seen the ground at the feet yet)."""
FLOATING_MAX_STRAY = 2
"""Returns between a floating surface and the reachable level beneath it that :func:`drop_floating` takes for
strays (range noise, the edge of a table top), not a face under the surface."""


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
def drop_floating(read, lv_all, nlv_all, x_min, y_min, res, max_step, gap, seed_radius,
                  max_stray=FLOATING_MAX_STRAY):  # pragma: no cover
  """Read the surface beneath a floating one: in place on ``read`` [nx, ny, 3] (height, x, y per cell).

  Every level of every cell (``lv_all``, ``cell_statistics.split_levels`` of all its points) is reachable or not: the
  levels within ``max_step`` of 0 of the cells within ``seed_radius`` of the foot-frame origin are, if they are
  surfaces (:func:`_surface`; the robot stands there; while none of them is, those of the cells within 2, 3 ...
  ``seed_radius``, out to the grid's corners), and so is a surface level within ``max_step`` of a
  reachable level of a 4-neighbour (an unmeasured cell passes on the heights it is entered at).
  A cell whose reading is not reachable reads the highest level more than ``max_step`` below it that is
  reachable, or that continues a reachable level of a 4-neighbour (within ``gap``: the floor beside a table, seen
  under it by a return or two), when at most ``max_stray`` returns lie between the two: air under a surface the
  robot cannot step onto, a table top or a rail over the floor. A box or a wall has a face under its edge; the
  bars of a grated tread are reached from the treads below them even where a cell reads the floor through them.
  Then the same floating surface (its reading within 2 ``gap``, a rail's slope across a cell; unreachable) in the
  4-neighbours of a changed cell, where nothing was seen beneath it, is unknown: its height is set to NaN (the
  rasterization leaves it invalid), and so on across it. Last, the same from each cell that reads a reachable
  level under an unreachable highest level more than ``max_step`` above it, with at most ``max_stray`` returns
  between the two (:func:`_floating_above`: the floor seen beside a rail, with a return of the rail), but only
  into cells with at most ``max_stray`` returns below their reading: a box's or a wall's face stops it at the
  edge. Nothing changes when no cell of the grid gives a seed. Returns the number of cells changed (NaN included).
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
  r = seed_radius
  r_max = np.hypot(max(abs(x_min), abs(x_min + nx * res)), max(abs(y_min), abs(y_min + ny * res)))  # the corners
  while True:  # out by seed_radius until a cell gives a seed (no cell twice: the inner ones gave none)
    r2 = r * r
    for i in range(nx):
      cx = x_min + (i + 0.5) * res
      for j in range(ny):
        cy = y_min + (j + 0.5) * res
        if cx * cx + cy * cy > r2:
          continue
        for k in range(nlv_all[i, j]):
          if abs(lv_all[i, j, k, 0]) <= max_step and _surface(lv_all[i, j, k], read[i, j, 0], gap):
            reach[i, j, k] = True
            qi[tail], qj[tail], qh[tail] = i, j, lv_all[i, j, k, 0]
            tail += 1
    if tail > 0 or r >= r_max or seed_radius <= 0:
      break
    r += seed_radius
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
  floating = np.full((nx, ny), np.nan)  # the height of the floating surface each changed (or seen-under) cell holds
  careful = np.zeros((nx, ny), np.bool_)  # spread from a cell that reads the floor seen under a floating surface
  head = 0
  tail = 0
  nunder = 0
  ui = np.empty(nx * ny, np.int64)  # the cells that read the floor seen under a floating surface
  uj = np.empty(nx * ny, np.int64)
  for i in range(nx):
    for j in range(ny):
      h = read[i, j, 0]
      if nlv_all[i, j] == 0:
        continue
      if _reached_at(reach, lv_all, nlv_all, i, j, h, gap):
        k = _floating_above(reach, lv_all, nlv_all, i, j, h, max_step, gap, max_stray)
        if k >= 0:
          floating[i, j] = lv_all[i, j, k, 0]
          careful[i, j] = True
          ui[nunder], uj[nunder] = i, j
          nunder += 1
        continue
      below = -1
      stray = 0
      for k in range(nlv_all[i, j] - 1, -1, -1):  # levels come lowest first: down from the reading
        lk = lv_all[i, j, k, 0]
        if lk >= h - gap:
          continue
        if h - lk > max_step and (reach[i, j, k] or _continues(reach, lv_all, nlv_all, passed, npassed, i, j, lk, gap)):
          below = k
          break
        stray += int(lv_all[i, j, k, 3])
        if stray > max_stray:
          break
      if below >= 0:
        floating[i, j] = h
        read[i, j, 0] = lv_all[i, j, below, 0]
        read[i, j, 1] = lv_all[i, j, below, 1]
        read[i, j, 2] = lv_all[i, j, below, 2]
        changed += 1
        qi[tail], qj[tail] = i, j
        tail += 1
  for u in range(nunder + 1):  # from the changed cells first, then from each cell seen under a floating surface
    while head < tail:  # the same floating surface where nothing was seen beneath it: unknown
      i, j = qi[head], qj[head]
      head += 1
      for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        a = i + di
        b = j + dj
        if a < 0 or a >= nx or b < 0 or b >= ny or nlv_all[a, b] == 0 or not np.isnan(floating[a, b]):
          continue
        h = read[a, b, 0]
        if (abs(h - floating[i, j]) <= 2 * gap and not _reached_at(reach, lv_all, nlv_all, a, b, h, gap)
            and (not careful[i, j] or _returns_below(lv_all, nlv_all, a, b, h - gap) <= max_stray)):
          floating[a, b] = h
          careful[a, b] = careful[i, j]
          read[a, b, 0] = np.nan
          changed += 1
          qi[tail], qj[tail] = a, b
          tail += 1
    if u < nunder:
      qi[tail], qj[tail] = ui[u], uj[u]
      tail += 1
  return changed


@njit(cache=True, nogil=True)
def _floating_above(reach, lv_all, nlv_all, i, j, h, max_step, gap, max_stray):  # pragma: no cover - compiled
  """The highest level of cell (i, j) when it is more than ``max_step`` above the cell's reading ``h``, not
  reachable, with at most ``max_stray`` returns between the two (the floor seen under a rail or a table top: no
  face under it); -1 otherwise."""
  top = nlv_all[i, j] - 1
  if lv_all[i, j, top, 0] - h <= max_step or reach[i, j, top]:
    return -1
  stray = 0
  for k in range(top):
    if lv_all[i, j, k, 0] > h + gap:
      stray += int(lv_all[i, j, k, 3])
  return top if stray <= max_stray else -1


@njit(cache=True, nogil=True)
def _returns_below(lv_all, nlv_all, i, j, h):  # pragma: no cover - compiled
  """The returns of cell (i, j) below ``h``: a box's face under its top, a table leg."""
  n = 0
  for k in range(nlv_all[i, j]):
    if lv_all[i, j, k, 0] < h:
      n += int(lv_all[i, j, k, 3])
  return n


@njit(cache=True, nogil=True)
def _reached_at(reach, lv_all, nlv_all, i, j, h, gap):  # pragma: no cover - compiled
  """Whether cell (i, j) has a reachable level within ``gap`` of ``h``."""
  for k in range(nlv_all[i, j]):
    if reach[i, j, k] and abs(lv_all[i, j, k, 0] - h) <= gap:
      return True
  return False


@njit(cache=True, nogil=True)
def _continues(reach, lv_all, nlv_all, passed, npassed, i, j, h, gap):  # pragma: no cover - compiled
  """Whether a 4-neighbour of cell (i, j) has a reachable level within ``gap`` of ``h`` (or, unmeasured, was
  entered at that height): the floor beside a table goes on under it, seen there by a return or two."""
  nx, ny = nlv_all.shape
  for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
    a = i + di
    b = j + dj
    if a < 0 or a >= nx or b < 0 or b >= ny:
      continue
    if _reached_at(reach, lv_all, nlv_all, a, b, h, gap):
      return True
    if nlv_all[a, b] == 0:
      for q in range(npassed[a, b]):
        if abs(passed[a, b, q] - h) <= gap:
          return True
  return False

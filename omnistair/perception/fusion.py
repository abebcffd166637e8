"""Fusion of a cloud into the rolling column grid (paper Sec. III-B-1), and the expiry of old slots.

Numba kernels (compiled once, cached on disk, GIL released) of :class:`omnistair.perception.rolling_map.RollingMap`:
:func:`fuse_points` validates the returns of one cloud (finite, in range, below the terrain band, inside the
window) and merges each into a slot of its column (running mean within ``merge_dz``, else the oldest slot);
:func:`expire_rows` removes the slots whose confidence ``exp(-age / tau)`` fell below the minimum.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

EMPTY_KEY = np.iinfo(np.int64).min


RETURN_OK, RETURN_NONFINITE, RETURN_OUT_OF_RANGE = 0, 1, 2


@njit(cache=True, nogil=True, inline="always")  # a call per return otherwise costs more than its work
def _check_return(x, y, z, ox, oy, oz, min_r2, max_r2):  # pragma: no cover - compiled
  """:data:`RETURN_OK`, or why the return (x, y, z) is dropped: non-finite, or its squared distance to the
  sensor origin (ox, oy, oz) outside [min_r2, max_r2].

  One range test on the common path: a squared distance inside the range is finite, so every coordinate is
  (an infinite or NaN coordinate makes it inf or NaN); finiteness is looked at only for a dropped return.
  """
  r2 = (x - ox) ** 2 + (y - oy) ** 2 + (z - oz) ** 2
  if r2 >= min_r2 and r2 <= max_r2:
    return RETURN_OK
  if math.isfinite(x) and math.isfinite(y) and math.isfinite(z):
    return RETURN_OUT_OF_RANGE
  return RETURN_NONFINITE


@njit(cache=True, nogil=True, inline="always")  # a call per return otherwise costs more than its work
def above_terrain_band(dx, dy, rise, max_rise, slope2):  # pragma: no cover - compiled
  """Whether a return ``rise`` m above the robot's soles, at horizontal offset (dx, dy) from the base, lies
  above the terrain band: higher than ``max_rise + slope * d`` (d = hypot(dx, dy), ``slope2`` = slope^2).

  No stair the robot can stand at the foot of rises faster than the band, so what lies above it
  (ceilings, door lintels, the underside of a flight overhead, table tops and handrails near the robot)
  is structure, not terrain. Compares squares: no square root per return.
  """
  over = rise - max_rise
  return over > 0.0 and over * over > slope2 * (dx * dx + dy * dy)


@njit(cache=True, nogil=True)
def _recycle_column(ix, iy, gx, gy, col_gx, col_gy, slot_t, slot_n):  # pragma: no cover - compiled
  """Key the storage column (ix, iy), which held another place, to the place (gx, gy): it forgets its points.
  (Called only then: the key test stays in the caller's loop, where it is fastest.)"""
  col_gx[ix, iy] = gx
  col_gy[ix, iy] = gy
  for k in range(slot_t.shape[2]):
    slot_t[ix, iy, k] = -np.inf
    slot_n[ix, iy, k] = 0


SORTED_INSERT_MIN_POINTS = 16_384
"""Clouds of at least this many returns are inserted column by column (:func:`fuse_points`); smaller ones in
arrival order, where the sort's fixed cost (a pass over the w * w columns, ~0.1 ms) outweighs its gain."""


@njit(cache=True, nogil=True)
def fuse_points(pts, origin, min_r2, max_r2, t, cgx, cgy, col_gx, col_gy, slot_xyz, slot_t, slot_n,
                res, merge_dz, max_n, t_expired, bx, by, soles_z, max_rise, slope2):  # pragma: no cover - compiled
  """Validate and insert odometry-frame points [N, 3] (float32 or float64, read in place) into the rolling
  column grid.

  A return above the terrain band (:func:`above_terrain_band`: base at (bx, by), soles at ``soles_z``) is
  dropped before it can take a slot. Returns (n_nonfinite, n_out_of_range, n_overhead, n_outside_window).

  Two passes: the first checks every return and finds its storage column; the second inserts the kept
  returns, in a cloud of at least :data:`SORTED_INSERT_MIN_POINTS` column by column in storage order (a
  stable counting sort), so the slots are walked through memory once, in order, instead of jumping between
  far columns at every return. A return changes only its own column, and a column's returns keep their
  order, so the map is bit for bit the one that inserting them in arrival order gives
  (tests/perception/test_fusion_reference.py).
  """
  w = col_gx.shape[0]
  k_slots = slot_t.shape[2]
  gx0 = cgx - w // 2  # the window's first column place
  gy0 = cgy - w // 2
  rx0 = gx0 % w  # its storage index: place gx0 + d is stored at (rx0 + d) mod w
  ry0 = gy0 % w
  ox = origin[0]
  oy = origin[1]
  oz = origin[2]
  n_pts = pts.shape[0]
  outside = 0
  nonfinite = 0
  out_of_range = 0
  overhead = 0
  col = np.empty(n_pts, np.int32)  # storage column ix * w + iy of a kept return, -1 for a dropped one
  by_column = n_pts >= SORTED_INSERT_MIN_POINTS
  start = np.zeros(w * w + 1 if by_column else 1, np.int32)  # returns per column, then where each column's run starts
  kept = 0
  for p in range(n_pts):
    col[p] = -1
    x = float(pts[p, 0])
    y = float(pts[p, 1])
    z = float(pts[p, 2])
    why = _check_return(x, y, z, ox, oy, oz, min_r2, max_r2)
    if why != RETURN_OK:
      nonfinite += why == RETURN_NONFINITE
      out_of_range += why == RETURN_OUT_OF_RANGE
      continue
    if above_terrain_band(x - bx, y - by, z - soles_z, max_rise, slope2):
      overhead += 1
      continue
    dx = int(math.floor(x / res)) - gx0
    dy = int(math.floor(y / res)) - gy0
    if dx < 0 or dx >= w or dy < 0 or dy >= w:
      outside += 1
      continue
    ix = rx0 + dx  # (gx mod w) without a division
    if ix >= w:
      ix -= w
    iy = ry0 + dy
    if iy >= w:
      iy -= w
    c = ix * w + iy
    col[p] = c
    kept += 1
    if by_column:
      start[c + 1] += 1
  order = np.empty(kept, np.int32)  # the kept returns in insertion order
  if by_column:  # column by column, in arrival order within one
    for c in range(w * w):
      start[c + 1] += start[c]
    for p in range(n_pts):
      c = col[p]
      if c >= 0:
        order[start[c]] = p
        start[c] += 1
  else:  # in arrival order
    q = 0
    for p in range(n_pts):
      if col[p] >= 0:
        order[q] = p
        q += 1
  for q in range(order.shape[0]):
    p = order[q]
    c = col[p]
    x = float(pts[p, 0])
    y = float(pts[p, 1])
    z = float(pts[p, 2])
    ix = c // w
    iy = c - ix * w
    gx = gx0 + (ix - rx0 if ix >= rx0 else ix - rx0 + w)  # the place the window puts at storage (ix, iy)
    gy = gy0 + (iy - ry0 if iy >= ry0 else iy - ry0 + w)
    if col_gx[ix, iy] != gx or col_gy[ix, iy] != gy:  # the column held another place: recycle
      _recycle_column(ix, iy, gx, gy, col_gx, col_gy, slot_t, slot_n)
    match = -1
    oldest = 0
    for k in range(k_slots):
      tk = slot_t[ix, iy, k]
      if tk > t_expired and abs(slot_xyz[ix, iy, k, 2] - z) < merge_dz:
        match = k
        break
      if tk < slot_t[ix, iy, oldest]:
        oldest = k
    if match >= 0:
      n = min(slot_n[ix, iy, match] + 1, max_n)
      slot_n[ix, iy, match] = n
      slot_xyz[ix, iy, match, 0] += (x - slot_xyz[ix, iy, match, 0]) / n
      slot_xyz[ix, iy, match, 1] += (y - slot_xyz[ix, iy, match, 1]) / n
      slot_xyz[ix, iy, match, 2] += (z - slot_xyz[ix, iy, match, 2]) / n
      slot_t[ix, iy, match] = t
    else:
      slot_xyz[ix, iy, oldest, 0] = x
      slot_xyz[ix, iy, oldest, 1] = y
      slot_xyz[ix, iy, oldest, 2] = z
      slot_t[ix, iy, oldest] = t
      slot_n[ix, iy, oldest] = 1
  return nonfinite, out_of_range, overhead, outside


@njit(cache=True, nogil=True)
def expire_rows(row0, nrows, slot_t, t_expired):  # pragma: no cover - compiled
  """Remove (mark empty) expired slots in `nrows` column rows from `row0`; returns live slots seen."""
  w = slot_t.shape[0]
  live = 0
  for r in range(row0, row0 + nrows):
    ix = r % w
    for iy in range(slot_t.shape[1]):
      for k in range(slot_t.shape[2]):
        if slot_t[ix, iy, k] <= t_expired:
          slot_t[ix, iy, k] = -np.inf
        else:
          live += 1
  return live

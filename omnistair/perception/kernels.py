"""Numba kernels of the rolling map (compiled once, cached on disk, GIL released)."""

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


@njit(cache=True, nogil=True, inline="always")  # a call per point otherwise costs more than its work
def in_protection_zone(dx, dy, z, bz, protect_r2, protect_depth):  # pragma: no cover - compiled
  """Whether a point at horizontal offset (dx, dy) from the base and height ``z`` lies in the self-protection
  zone Z_safe: the vertical cylinder of squared radius ``protect_r2`` under the base height ``bz``, from
  ``bz`` down ``protect_depth``."""
  return dx * dx + dy * dy <= protect_r2 and z <= bz and z >= bz - protect_depth


@njit(cache=True, nogil=True)
def gather_snapshot(cgx, cgy, bx, by, bz, t, col_gx, col_gy, slot_xyz, slot_t, slot_n,
                    res, radius, t_expired, protect_r, protect_depth):  # pragma: no cover
  """Lock the protection zone and copy live slots within `radius` of the base into flat arrays.

  Returns (xyz [M, 3] float32, t_obs [M] float64, n [M] int16, protected [M] bool).
  """
  w = col_gx.shape[0]
  k_slots = slot_t.shape[2]
  half = w // 2
  span = int(math.ceil(radius / res)) + 1
  gx0 = max(cgx - half, int(math.floor(bx / res)) - span)
  gx1 = min(cgx - half + w, int(math.floor(bx / res)) + span + 1)
  gy0 = max(cgy - half, int(math.floor(by / res)) - span)
  gy1 = min(cgy - half + w, int(math.floor(by / res)) + span + 1)
  cap = max(0, (gx1 - gx0)) * max(0, (gy1 - gy0)) * k_slots
  xyz = np.empty((cap, 3), np.float32)
  tobs = np.empty(cap, np.float64)
  cnt = np.empty(cap, np.int16)
  prot = np.empty(cap, np.bool_)
  m = 0
  r2 = radius * radius
  p2 = protect_r * protect_r
  for gx in range(gx0, gx1):
    ix = gx % w
    for gy in range(gy0, gy1):
      iy = gy % w
      if col_gx[ix, iy] != gx or col_gy[ix, iy] != gy:
        continue
      for k in range(k_slots):
        tk = slot_t[ix, iy, k]
        if tk <= t_expired:
          continue
        dx = slot_xyz[ix, iy, k, 0] - bx
        dy = slot_xyz[ix, iy, k, 1] - by
        if dx * dx + dy * dy > r2:
          continue
        z = slot_xyz[ix, iy, k, 2]
        inside = in_protection_zone(dx, dy, z, bz, p2, protect_depth)
        if inside:
          slot_t[ix, iy, k] = t  # confidence locked to the maximum
          tk = t
        xyz[m, 0] = slot_xyz[ix, iy, k, 0]
        xyz[m, 1] = slot_xyz[ix, iy, k, 1]
        xyz[m, 2] = z
        tobs[m] = tk
        cnt[m] = slot_n[ix, iy, k]
        prot[m] = inside
        m += 1
  return xyz[:m].copy(), tobs[:m].copy(), cnt[:m].copy(), prot[:m].copy()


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


STAT_MEDIAN, STAT_MAX, STAT_LEVEL, STAT_TOP = 0, 1, 2, 3
"""Cell statistics of :func:`rasterize` (``RollingMapCfg.cell_statistic`` 'median', 'max', 'level', 'top')."""


@njit(cache=True, nogil=True)
def _sort_by_height(h, px, py):  # pragma: no cover - compiled
  """Insertion sort of the (h, px, py) triples by h, in place (cells hold a few dozen points)."""
  for a in range(1, h.shape[0]):
    vh, vx, vy = h[a], px[a], py[a]
    b = a - 1
    while b >= 0 and h[b] > vh:
      h[b + 1], px[b + 1], py[b + 1] = h[b], px[b], py[b]
      b -= 1
    h[b + 1], px[b + 1], py[b + 1] = vh, vx, vy


LEVEL_FIELDS = 6
"""Columns of a level row of :func:`split_levels`: median height, centroid x, centroid y, point count, the bit
mask of the cell quadrants its points lie in (bit ``(x >= cx) + 2 * (y >= cy)``; 15: all four), and its
height span (highest - lowest point: a flat surface's is a few cm, a vertical face's more)."""
ALL_QUADRANTS = 15
FLOATING_SEED_RADIUS = 0.3
"""m; :func:`drop_floating` starts from the measured cells within this of the foot-frame origin."""


@njit(cache=True, nogil=True)
def split_levels(h, px, py, cx, cy, gap, lv):  # pragma: no cover - compiled
  """Split a cell's points into levels; returns their number L and fills ``lv[:L]`` with the
  :data:`LEVEL_FIELDS` of each level (quadrants around the cell centre (cx, cy)), lowest level first.

  The heights [n] are sorted (with their xy, in place) and a jump of more than
  ``gap`` between sorted heights starts a new level. ``lv``: [>= n, LEVEL_FIELDS] scratch.
  """
  _sort_by_height(h, px, py)
  n = h.shape[0]
  nl = 0
  start = 0
  sx = 0.0
  sy = 0.0
  quads = 0
  for q in range(n):
    sx += px[q]
    sy += py[q]
    quads |= 1 << ((px[q] >= cx) + 2 * (py[q] >= cy))
    if q == n - 1 or h[q + 1] - h[q] > gap:
      m = q + 1 - start
      mid = start + m // 2
      lv[nl, 0] = h[mid] if m % 2 else 0.5 * (h[mid - 1] + h[mid])
      lv[nl, 1] = sx / m
      lv[nl, 2] = sy / m
      lv[nl, 3] = m
      lv[nl, 4] = quads
      lv[nl, 5] = h[q] - h[start]
      nl += 1
      start = q + 1
      sx = 0.0
      sy = 0.0
      quads = 0
  return nl


@njit(cache=True, nogil=True)
def nearest_level(lv, nl, cx, cy):  # pragma: no cover - compiled
  """Index of the level of ``lv[:nl]`` whose centroid is nearest the cell centre (cx, cy) (the lowest on a tie)."""
  best = 0
  best_d = np.inf
  for k in range(nl):
    d = (lv[k, 1] - cx) ** 2 + (lv[k, 2] - cy) ** 2
    if d < best_d:
      best_d = d
      best = k
  return best


@njit(cache=True, nogil=True)
def level_statistic(h, px, py, cx, cy, gap):  # pragma: no cover - compiled
  """(height, centroid x, centroid y) of the level whose points' xy centroid is nearest the cell centre (cx, cy).

  The heights [n] are split into levels (:func:`split_levels`); the height is the median of the chosen
  level. For a cell split by a straight riser into two uniformly sampled treads, the tread holding the
  centre has the nearer centroid. Sorts the three arrays in place.
  """
  lv = np.empty((h.shape[0], LEVEL_FIELDS))
  k = nearest_level(lv, split_levels(h, px, py, cx, cy, gap, lv), cx, cy)
  return lv[k, 0], lv[k, 1], lv[k, 2]


@njit(cache=True, nogil=True)
def _holds(lv, nlv, a, b, height, gap, spanning):  # pragma: no cover - compiled
  """Whether cell (a, b) has a level within ``gap`` of ``height`` (with points in all four quadrants, if
  ``spanning``)."""
  for k in range(nlv[a, b]):
    if abs(lv[a, b, k, 0] - height) <= gap and (not spanning or lv[a, b, k, 4] == ALL_QUADRANTS):
      return True
  return False


@njit(cache=True, nogil=True)
def _seen_through(lv, nlv, i, j, upper, lower, gap):  # pragma: no cover - compiled
  """Whether at least 7 in 8 of the neighbours of cell (i, j) inside the grid (and at least three) hold both
  the heights ``upper`` and ``lower`` (within ``gap``): a surface seen through all around, as a grating over
  the floor is (one neighbour may have missed the bars). At a solid nosing the cells above the riser hold
  no lower tread."""
  nx, ny = nlv.shape
  inside = 0
  both = 0
  for a in range(i - 1, i + 2):
    for b in range(j - 1, j + 2):
      if (a == i and b == j) or a < 0 or a >= nx or b < 0 or b >= ny:
        continue
      inside += 1
      both += _holds(lv, nlv, a, b, upper, gap, False) and _holds(lv, nlv, a, b, lower, gap, False)
  return both >= 3 and 8 * both >= 7 * inside


@njit(cache=True, nogil=True)
def top_levels(lv, nlv, lv_all, nlv_all, x_min, y_min, res, gap):  # pragma: no cover - compiled
  """The 'top' cell statistic over the grid: (height, centroid x, centroid y) [nx, ny, 3] each cell reads.

  ``lv`` / ``nlv`` are every cell's levels (:func:`split_levels`) of the points 'level' uses (the supported
  ones when there are any), ``lv_all`` / ``nlv_all`` those of all its points, single returns included (a
  grating's bar tops are often seen once). A cell reads the highest level of all its points more than
  ``gap`` above its 'level' reading (the level nearest the centre), that is a surface across the cell:
  of at least two points with a level of ``lv`` at its height (within ``gap``) that has points in all
  four quadrants around the cell centre, or a level the 'level' reading is seen through (7 in 8 of the
  neighbours inside the grid, at least three, hold both heights within ``gap``). Else the cell reads what
  'level' reads. The bar tops of a grating span the cell, or lie over the floor in nearly every neighbour
  too, and win over the floor seen through its gaps. A tread beyond a riser that crosses the cell never spans it
  (a half-plane that misses the centre misses a whole quadrant) and is not seen through (the cells above the
  riser hold no lower tread): at a solid nosing the tread under the centre is read.
  """
  nx, ny = nlv.shape
  out = np.zeros((nx, ny, 3))
  for i in range(nx):
    cx = x_min + (i + 0.5) * res
    for j in range(ny):
      cy = y_min + (j + 0.5) * res
      if nlv[i, j] == 0:
        continue
      near = nearest_level(lv[i, j], nlv[i, j], cx, cy)
      reading = lv[i, j, near, 0]
      out[i, j, 0] = reading
      out[i, j, 1] = lv[i, j, near, 1]
      out[i, j, 2] = lv[i, j, near, 2]
      for k in range(nlv_all[i, j] - 1, -1, -1):
        top = lv_all[i, j, k]
        if top[0] <= reading + gap:
          break
        spans = top[3] >= 2 and _holds(lv, nlv, i, j, top[0], gap, True)
        if spans or _seen_through(lv_all, nlv_all, i, j, top[0], reading, gap):
          out[i, j, 0] = top[0]
          out[i, j, 1] = top[1]
          out[i, j, 2] = top[2]
          break
  return out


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

  Every level of every cell (``lv_all``, :func:`split_levels` of all its points) is reachable or not: the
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


@njit(cache=True, nogil=True)
def rasterize(xyz, tobs, cnt, prot, fx, fy, fz, cos_yaw, sin_yaw, t, tau, min_conf,
              bx, by, bz, protect_r, protect_depth, nx, ny, res, x_min, y_min, max_per_cell,
              mode, level_gap, floating_step):  # pragma: no cover
  """2.5D rasterization of snapshot points into the foot-frame grid.

  Cell statistic (``mode``): the median, the highest or the nearest level (:func:`level_statistic`) of the
  cell's *supported* points (slots merged from >= 2 returns), or 'top', the highest level across the cell
  (:func:`top_levels`, single returns included for the levels above that one), with floating surfaces
  read through (:func:`drop_floating`, when ``floating_step`` > 0); a cell with single returns only takes
  the same statistic of those, so one stray return never sets a cell that has support. Beyond ``max_per_cell``
  points a cell keeps the first ones (the running maximum for 'max'). Returns (height, invalid,
  confidence, offset): ``offset`` [nx, ny, 2] is the xy centroid of the points the statistic chose (for
  'level' and 'top' the chosen level), relative to the cell centre in cells (in [-0.5, 0.5]), 0 in invalid
  cells: a cell whose height comes from a sliver of an upper tread at its side reads far off centre, a fully
  seen tread cell near 0.
  """
  conf_cell = np.zeros((nx, ny))
  sup = np.empty((nx, ny, 3, max_per_cell))  # (height, x, y) of each kept point
  nsup = np.zeros((nx, ny), np.int64)
  singles = np.empty((nx, ny, 3, max_per_cell))
  nsing = np.zeros((nx, ny), np.int64)
  p2 = protect_r * protect_r
  for p in range(xyz.shape[0]):
    px = xyz[p, 0]
    py = xyz[p, 1]
    pz = xyz[p, 2]
    if prot[p] or in_protection_zone(px - bx, py - by, pz, bz, p2, protect_depth):
      c = 1.0
    else:
      age = max(0.0, t - tobs[p])
      c = math.exp(-age / tau)
      if c < min_conf:
        continue
    lx = cos_yaw * (px - fx) + sin_yaw * (py - fy)
    ly = -sin_yaw * (px - fx) + cos_yaw * (py - fy)
    fi = math.floor((lx - x_min) / res)
    fj = math.floor((ly - y_min) / res)
    if fi < 0 or fi >= nx or fj < 0 or fj >= ny:
      continue
    i = int(fi)
    j = int(fj)
    h = pz - fz
    if c > conf_cell[i, j]:
      conf_cell[i, j] = c
    if cnt[p] >= 2:
      k = nsup[i, j]
      if k < max_per_cell:
        sup[i, j, 0, k] = h
        sup[i, j, 1, k] = lx
        sup[i, j, 2, k] = ly
        nsup[i, j] += 1
      elif mode == STAT_MAX:
        sup[i, j, 0, 0] = max(sup[i, j, 0, 0], h)
    elif nsing[i, j] < max_per_cell:
      k = nsing[i, j]
      singles[i, j, 0, k] = h
      singles[i, j, 1, k] = lx
      singles[i, j, 2, k] = ly
      nsing[i, j] += 1
  height = np.zeros((nx, ny), np.float32)
  invalid = np.ones((nx, ny), np.bool_)
  offset = np.zeros((nx, ny, 2), np.float32)
  lv = np.empty((nx, ny, max_per_cell, LEVEL_FIELDS))  # every cell's levels ('level', 'top'), or its value
  nlv = np.zeros((nx, ny), np.int64)
  top = mode == STAT_TOP
  lv_all = np.empty((nx, ny, 2 * max_per_cell if top else 1, LEVEL_FIELDS))  # 'top': of every point
  nlv_all = np.zeros((nx, ny), np.int64)
  pts = np.empty((3, 2 * max_per_cell))  # one cell's (height, x, y) for 'top'
  for i in range(nx):
    cx = x_min + (i + 0.5) * res
    for j in range(ny):
      cy = y_min + (j + 0.5) * res
      if nsup[i, j] > 0:
        v = sup[i, j]
        n = nsup[i, j]
      elif nsing[i, j] > 0:
        v = singles[i, j]
        n = nsing[i, j]
      else:
        continue
      if mode == STAT_LEVEL or top:
        nlv[i, j] = split_levels(v[0, :n], v[1, :n], v[2, :n], cx, cy, level_gap, lv[i, j])
      else:
        lv[i, j, 0, 0] = v[0, :n].max() if mode == STAT_MAX else np.median(v[0, :n])
        lv[i, j, 0, 1] = v[1, :n].mean()
        lv[i, j, 0, 2] = v[2, :n].mean()
        nlv[i, j] = 1
      if top:
        ns, n1 = nsup[i, j], nsing[i, j]
        pts[:, :ns] = sup[i, j, :, :ns]
        pts[:, ns:ns + n1] = singles[i, j, :, :n1]
        m = ns + n1
        nlv_all[i, j] = split_levels(pts[0, :m], pts[1, :m], pts[2, :m], cx, cy, level_gap, lv_all[i, j])
  if top:
    read = top_levels(lv, nlv, lv_all, nlv_all, x_min, y_min, res, level_gap)
    if floating_step > 0:
      drop_floating(read, lv_all, nlv_all, x_min, y_min, res, floating_step, level_gap, FLOATING_SEED_RADIUS)
  for i in range(nx):
    cx = x_min + (i + 0.5) * res
    for j in range(ny):
      cy = y_min + (j + 0.5) * res
      if nlv[i, j] == 0:
        continue
      if top:
        hv, mx, my = read[i, j, 0], read[i, j, 1], read[i, j, 2]
      else:
        k = nearest_level(lv[i, j], nlv[i, j], cx, cy) if mode == STAT_LEVEL else 0
        hv, mx, my = lv[i, j, k, 0], lv[i, j, k, 1], lv[i, j, k, 2]
      height[i, j] = hv
      offset[i, j, 0] = (mx - cx) / res
      offset[i, j, 1] = (my - cy) / res
      invalid[i, j] = False
  return height, invalid, conf_cell, offset

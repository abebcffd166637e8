"""Numba kernels of the rolling map (compiled once, cached on disk, GIL released)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

EMPTY_KEY = np.iinfo(np.int64).min


RETURN_OK, RETURN_NONFINITE, RETURN_OUT_OF_RANGE = 0, 1, 2


@njit(cache=True, nogil=True, inline="always")  # a call per return otherwise costs more than its work
def _check_return(x, y, z, origin, min_r2, max_r2):  # pragma: no cover - compiled
  """:data:`RETURN_OK`, or why the return (x, y, z) is dropped: non-finite, or its squared distance to the
  sensor ``origin`` outside [min_r2, max_r2]."""
  if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
    return RETURN_NONFINITE
  r2 = (x - origin[0]) ** 2 + (y - origin[1]) ** 2 + (z - origin[2]) ** 2
  return RETURN_OUT_OF_RANGE if r2 < min_r2 or r2 > max_r2 else RETURN_OK


@njit(cache=True, nogil=True)
def _recycle_column(ix, iy, gx, gy, col_gx, col_gy, col_ceil_t, slot_t, slot_n):  # pragma: no cover - compiled
  """Key the storage column (ix, iy), which held another place, to the place (gx, gy): it forgets its points
  and its ray ceiling. (Called only then: the key test stays in the caller's loop, where it is fastest.)"""
  col_gx[ix, iy] = gx
  col_gy[ix, iy] = gy
  col_ceil_t[ix, iy] = -np.inf
  for k in range(slot_t.shape[2]):
    slot_t[ix, iy, k] = -np.inf
    slot_n[ix, iy, k] = 0


@njit(cache=True, nogil=True)
def fuse_points(pts, origin, min_r2, max_r2, t, cgx, cgy, col_gx, col_gy, slot_xyz, slot_t, slot_n,
                res, merge_dz, max_n, t_expired, col_ceil_t):  # pragma: no cover - compiled
  """Validate and insert odometry-frame points [N, 3] into the rolling column grid (one pass); a
  recycled column also forgets its ray ceiling (``col_ceil_t``, :func:`carve_rays`).

  Returns (n_nonfinite, n_out_of_range, n_outside_window).
  """
  w = col_gx.shape[0]
  k_slots = slot_t.shape[2]
  half = w // 2
  outside = 0
  nonfinite = 0
  out_of_range = 0
  for p in range(pts.shape[0]):
    x = float(pts[p, 0])
    y = float(pts[p, 1])
    z = float(pts[p, 2])
    why = _check_return(x, y, z, origin, min_r2, max_r2)
    if why != RETURN_OK:
      nonfinite += why == RETURN_NONFINITE
      out_of_range += why == RETURN_OUT_OF_RANGE
      continue
    gx = int(math.floor(x / res))
    gy = int(math.floor(y / res))
    if gx < cgx - half or gx >= cgx - half + w or gy < cgy - half or gy >= cgy - half + w:
      outside += 1
      continue
    ix = gx % w
    iy = gy % w
    if col_gx[ix, iy] != gx or col_gy[ix, iy] != gy:  # the column held another place: recycle
      _recycle_column(ix, iy, gx, gy, col_gx, col_gy, col_ceil_t, slot_t, slot_n)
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
  return nonfinite, out_of_range, outside


@njit(cache=True, nogil=True)
def gather_snapshot(cgx, cgy, bx, by, bz, t, col_gx, col_gy, slot_xyz, slot_t, slot_n,
                    res, radius, t_expired, protect_r, protect_depth, col_ceil, col_ceil_t,
                    ceilings):  # pragma: no cover
  """Lock the protection zone and copy live slots within `radius` of the base into flat arrays, and with
  ``ceilings`` the live ray ceilings of the columns whose centre lies within `radius` too (those in the
  zone locked as its points: they live as long as the points under the robot).

  Returns (xyz [M, 3] float32, t_obs [M] float64, n [M] int16, protected [M] bool, ceiling xyz [C, 3]
  float32 (column centre, ceiling), ceiling t [C] float64); C = 0 without ``ceilings``.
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
  n_cols = cap // k_slots if ceilings else 0
  cxyz = np.empty((n_cols, 3), np.float32)
  ct = np.empty(n_cols, np.float64)
  m = 0
  mc = 0
  r2 = radius * radius
  p2 = protect_r * protect_r
  for gx in range(gx0, gx1):
    ix = gx % w
    for gy in range(gy0, gy1):
      iy = gy % w
      if col_gx[ix, iy] != gx or col_gy[ix, iy] != gy:
        continue
      if ceilings and col_ceil_t[ix, iy] > t_expired:
        cx = (gx + 0.5) * res
        cy = (gy + 0.5) * res
        d2 = (cx - bx) ** 2 + (cy - by) ** 2
        zc = col_ceil[ix, iy]
        if d2 <= r2:
          if d2 <= p2 and zc <= bz and zc >= bz - protect_depth:
            col_ceil_t[ix, iy] = t  # locked with the points under the robot
          cxyz[mc, 0] = cx
          cxyz[mc, 1] = cy
          cxyz[mc, 2] = zc
          ct[mc] = col_ceil_t[ix, iy]
          mc += 1
      for k in range(k_slots):
        tk = slot_t[ix, iy, k]
        if tk <= t_expired:
          continue
        dx = slot_xyz[ix, iy, k, 0] - bx
        dy = slot_xyz[ix, iy, k, 1] - by
        d2 = dx * dx + dy * dy
        if d2 > r2:
          continue
        z = slot_xyz[ix, iy, k, 2]
        inside = d2 <= p2 and z <= bz and z >= bz - protect_depth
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
  return xyz[:m].copy(), tobs[:m].copy(), cnt[:m].copy(), prot[:m].copy(), cxyz[:mc].copy(), ct[:mc].copy()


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


NO_CEILING = 100.0
"""Ray ceiling of a place no ray has passed over (m, finite so that networks and ONNX can take it)."""


@njit(cache=True, nogil=True, inline="always")  # a call per point or sample otherwise costs more than its work
def _slab(o, u, lo, hi):  # pragma: no cover - compiled
  """The interval of d >= 0 with lo <= o + d u <= hi (empty as (1, 0))."""
  if abs(u) < 1e-12:
    return (0.0, np.inf) if lo <= o <= hi else (1.0, 0.0)
  a, b = (lo - o) / u, (hi - o) / u
  return (min(a, b), max(a, b))


@njit(cache=True, nogil=True)
def carve_rays(pts, origin, min_r2, max_r2, t, cgx, cgy, col_gx, col_gy, slot_t, slot_n, col_ceil, col_ceil_t,
               res, bx, by, bz, half_side, step, skip, t_expired):  # pragma: no cover - compiled
  """Record, per storage column, the lowest height at which a ray passed over it (the column's ray ceiling).

  Each valid return of ``pts`` [N, 3] (the points :func:`fuse_points` accepts) is a ray from ``origin``;
  it is sampled every ``step`` m of horizontal distance inside the square of half-side ``half_side``
  around the base (bx, by), where it is below the base (``bz``; higher up it bounds nothing the map
  holds), up to ``skip`` m short of the return (so range noise does not put the ray under the surface
  it hit). A column takes the ray's height there when that is lower than its live
  ceiling or its ceiling is older than ``t_expired``; a column keyed to another place is recycled as
  :func:`fuse_points` does. Returns the number of samples written.
  """
  w = col_gx.shape[0]
  half = w // 2
  ox, oy, oz = origin[0], origin[1], origin[2]
  written = 0
  for p in range(pts.shape[0]):
    x = float(pts[p, 0])
    y = float(pts[p, 1])
    z = float(pts[p, 2])
    if _check_return(x, y, z, origin, min_r2, max_r2) != RETURN_OK:
      continue
    length = math.hypot(x - ox, y - oy)
    if length <= skip:
      continue
    ux = (x - ox) / length
    uy = (y - oy) / length
    a0, a1 = _slab(ox, ux, bx - half_side, bx + half_side)
    b0, b1 = _slab(oy, uy, by - half_side, by + half_side)
    d0 = max(0.0, a0, b0)
    d1 = min(length - skip, a1, b1)
    if d1 < d0:
      continue
    slope = (z - oz) / length
    if oz >= bz:  # the part of the ray below the base
      if slope >= 0.0:
        continue
      d0 = max(d0, (oz - bz) / -slope)
    if d1 < d0:
      continue
    for q in range(int(math.ceil(d0 / step)), int(math.floor(d1 / step)) + 1):
      d = q * step
      gx = int(math.floor((ox + d * ux) / res))
      gy = int(math.floor((oy + d * uy) / res))
      if gx < cgx - half or gx >= cgx - half + w or gy < cgy - half or gy >= cgy - half + w:
        continue
      ix = gx % w
      iy = gy % w
      if col_gx[ix, iy] != gx or col_gy[ix, iy] != gy:
        _recycle_column(ix, iy, gx, gy, col_gx, col_gy, col_ceil_t, slot_t, slot_n)
      h = oz + d * slope
      if col_ceil_t[ix, iy] <= t_expired or h < col_ceil[ix, iy]:
        col_ceil[ix, iy] = h
        col_ceil_t[ix, iy] = t
      written += 1
  return written


@njit(cache=True, nogil=True)
def rasterize_ceilings(xyz, tc, fx, fy, fz, cos_yaw, sin_yaw, t, tau, min_conf, nx, ny, res, x_min,
                       y_min):  # pragma: no cover - compiled
  """[nx, ny, 2, 2] float32: per cell quadrant (index 1 = front / left half, as in :func:`quadrant_heights`)
  the lowest live column ceiling whose centre falls in it, relative to the foot frame (m);
  :data:`NO_CEILING` where none. A ceiling is live while exp(-age / tau) >= ``min_conf``."""
  out = np.full((nx, ny, 2, 2), NO_CEILING, np.float32)
  max_age = tau * math.log(1.0 / min_conf)
  for p in range(xyz.shape[0]):
    if t - tc[p] > max_age:
      continue
    lx = cos_yaw * (xyz[p, 0] - fx) + sin_yaw * (xyz[p, 1] - fy)
    ly = -sin_yaw * (xyz[p, 0] - fx) + cos_yaw * (xyz[p, 1] - fy)
    fi = (lx - x_min) / res
    fj = (ly - y_min) / res
    if fi < 0 or fi >= nx or fj < 0 or fj >= ny:
      continue
    i = int(fi)
    j = int(fj)
    a = 1 if fi - i >= 0.5 else 0
    b = 1 if fj - j >= 0.5 else 0
    h = xyz[p, 2] - fz
    if h < out[i, j, a, b]:
      out[i, j, a, b] = h
  return out


STAT_MEDIAN, STAT_MAX, STAT_LEVEL = 0, 1, 2
"""Cell statistics of :func:`rasterize` (``RollingMapCfg.cell_statistic`` 'median', 'max', 'level')."""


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


@njit(cache=True, nogil=True)
def level_statistic(h, px, py, cx, cy, gap):  # pragma: no cover - compiled
  """(height, centroid x, centroid y) of the level whose points' xy centroid is nearest the cell centre (cx, cy).

  The heights [n] are split into levels where the sorted heights jump by more than ``gap``; the
  height is the median of the chosen level. For a cell split by a straight riser into two
  uniformly sampled treads, the tread holding the centre has the nearer centroid. Sorts the
  three arrays in place.
  """
  _sort_by_height(h, px, py)
  n = h.shape[0]
  best_d = np.inf
  best = 0.0
  best_x = cx
  best_y = cy
  start = 0
  sx = 0.0
  sy = 0.0
  for q in range(n):
    sx += px[q]
    sy += py[q]
    if q == n - 1 or h[q + 1] - h[q] > gap:
      m = q + 1 - start
      d = (sx / m - cx) ** 2 + (sy / m - cy) ** 2
      if d < best_d:
        best_d = d
        mid = start + m // 2
        best = h[mid] if m % 2 else 0.5 * (h[mid - 1] + h[mid])
        best_x = sx / m
        best_y = sy / m
      start = q + 1
      sx = 0.0
      sy = 0.0
  return best, best_x, best_y


@njit(cache=True, nogil=True)
def _cell_value(h, px, py, cx, cy, mode, gap):  # pragma: no cover - compiled
  """(height, centroid x, centroid y) of the points the cell statistic chose (all of them but for 'level')."""
  if mode == STAT_LEVEL:
    return level_statistic(h, px, py, cx, cy, gap)
  value = h.max() if mode == STAT_MAX else np.median(h)
  return value, px.mean(), py.mean()


@njit(cache=True, nogil=True)
def quadrant_heights(h, px, py, cx, cy, value, out, tmp):  # pragma: no cover - compiled
  """Fill ``out`` [2, 2, 2] (zeros on entry) with the cell's quadrants: ``out[a, b]`` = (median height of
  the points in quadrant (a, b) minus ``value``, 1) where a = 1 is x >= cx (front) and b = 1 is y >= cy
  (left); (0, 0) for a quadrant without points. Sorts the three arrays by height in place (a no-op
  after :func:`level_statistic`), so each quadrant's points are gathered in order into ``tmp``
  (scratch of at least ``len(h)``)."""
  _sort_by_height(h, px, py)
  for a in range(2):
    for b in range(2):
      m = 0
      for q in range(h.shape[0]):
        if (px[q] >= cx) == (a == 1) and (py[q] >= cy) == (b == 1):
          tmp[m] = h[q]
          m += 1
      if m > 0:
        med = tmp[m // 2] if m % 2 else 0.5 * (tmp[m // 2 - 1] + tmp[m // 2])
        out[a, b, 0] = med - value
        out[a, b, 1] = 1.0


@njit(cache=True, nogil=True)
def rasterize(xyz, tobs, cnt, prot, fx, fy, fz, cos_yaw, sin_yaw, t, tau, min_conf,
              bx, by, bz, protect_r, protect_depth, nx, ny, res, x_min, y_min, max_per_cell,
              mode, level_gap, quadrants):  # pragma: no cover
  """2.5D rasterization of snapshot points into the foot-frame grid.

  Cell statistic (``mode``): the median, the highest, or the nearest level (:func:`level_statistic`)
  of the cell's *supported* points (slots merged from >= 2 returns); a cell with single returns
  only takes the same statistic of those, so one stray return never sets a cell that has support.
  Beyond ``max_per_cell`` points a cell keeps the first ones (the running maximum for 'max').
  Returns (height, invalid, confidence, height_range, offset, sub_cells): ``height_range`` is the range (max - min)
  of the heights the statistic was taken over, 0 in invalid cells; a cell that a riser crosses holds
  returns of both treads and reads about the riser height, a tread cell reads its noise. ``offset``
  [nx, ny, 2] is the xy centroid of the points the statistic chose (for 'level' the chosen level),
  relative to the cell centre in cells (in [-0.5, 0.5]), 0 in invalid cells: a cell whose height
  comes from a sliver of an upper tread at its side reads far off centre, a fully seen tread cell
  near 0. ``sub_cells`` [nx, ny, 2, 2, 2] gives the cell's 2 x 2 quadrants
  (:func:`quadrant_heights`: each quadrant's median height minus the cell's height, and whether it
  holds points), 0 in invalid cells: a riser inside the cell shows as quadrants a riser apart, a
  cell seen only on one side as empty quadrants on the other; all 0 unless ``quadrants`` (the pass
  costs about a sixth of the extraction and only networks taking ``sub_cells`` need it).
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
    dx = px - bx
    dy = py - by
    locked = prot[p] or (dx * dx + dy * dy <= p2 and pz <= bz and pz >= bz - protect_depth)
    if locked:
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
  height_range = np.zeros((nx, ny), np.float32)
  offset = np.zeros((nx, ny, 2), np.float32)
  sub_cells = np.zeros((nx, ny, 2, 2, 2), np.float32)
  scratch = np.empty(max_per_cell)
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
      height_range[i, j] = v[0, :n].max() - v[0, :n].min()
      height[i, j], mx, my = _cell_value(v[0, :n], v[1, :n], v[2, :n], cx, cy, mode, level_gap)
      if quadrants:
        quadrant_heights(v[0, :n], v[1, :n], v[2, :n], cx, cy, height[i, j], sub_cells[i, j], scratch)
      offset[i, j, 0] = (mx - cx) / res
      offset[i, j, 1] = (my - cy) / res
      invalid[i, j] = False
  return height, invalid, conf_cell, height_range, offset, sub_cells

"""The snapshot of the rolling map: its live slots near the base, with the self-protection zone Z_safe locked.

Numba kernels (compiled once, cached on disk, GIL released): :func:`gather_snapshot` copies the live slots
within ``snapshot_radius`` of the base into the flat arrays of a
:class:`omnistair.perception.rolling_map.MapSnapshot`, and refreshes the observation time of those inside
Z_safe (:func:`in_protection_zone`: the vertical cylinder under the base, paper Sec. III-B-1), whose
confidence stays 1.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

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

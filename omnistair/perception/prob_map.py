"""Classical baseline: a Fankhauser-style probabilistic elevation map (numpy + numba only).

After Fankhauser et al., "Probabilistic Terrain Mapping for Mobile Robots with Uncertain
Localization" (RA-L 2018) and ETH/ANYbotics ``elevation_mapping`` (``ElevationMap::add``), with
the same output as :class:`omnistair.perception.rolling_map.RollingMap`: a 28 x 20 foot-frame
:class:`LocalMap`.

Storage: a square robot-centric window of ``size`` m at ``resolution`` in the odometry frame,
``n x n`` cells (``n = size / resolution``, even), each with a height ``h`` (float32), a height
variance ``v`` (float32, ``inf`` = no data) and the time ``t_upd`` (float64) the variance refers
to. The window spans the global cells ``[o, o + n)`` per axis with
``o = floor(base / resolution) - n / 2``; global cell ``g`` lives at storage index ``g mod n``
(grid_map's circular buffer). Recentring on the base at each fusion moves ``o`` only; the
rows / columns that scroll out are cleared (``v = inf``) and nothing else is touched.

Measurement model (one height variance per point, range- and incidence-dependent). The
Pomerleau/ETH laser model is anisotropic: ``sigma_beam`` along the beam, ``sigma_radius`` across
it. Projecting that covariance on z for a beam of unit direction ``u`` gives::

  sigma_beam   = range_sigma + range_sigma_per_m * d           (Livox Mid-360: 2 cm 1-sigma)
  sigma_radius = beam_constant + beam_angle * d                (angular precision 0.15 deg)
  r = sigma_beam^2 u_z^2 + sigma_radius^2 (1 - u_z^2) + (attitude_sigma * d_xy)^2 + pose_sigma_z^2

with ``d`` the range and ``d_xy`` its horizontal part. Seen from the head, steep beams near the
robot carry the range noise and grazing far beams the angular noise, so on flat ground ``r``
falls to a minimum near 2.5 m and then grows with range. The attitude term is the first-order
height error of a roll/pitch error of the odometry (ETH propagates the full pose covariance; a
constant attitude sigma stands in for it). See :func:`measurement_variance`.

Per-cell 1-D Kalman filter (random-walk height):

* prediction: ``v(t) = v(t_upd) + process_noise * (t - t_upd)``, applied lazily at fusion and
  extraction, so a cell that is not observed grows uncertain at ``process_noise`` m^2/s.
* validity (ETH ``clean()``): a cell whose predicted variance exceeds ``max_variance`` holds no
  data (it is reported invalid, and the next measurement re-initialises it); fused variances
  are clamped below at ``min_variance``.
* update of a cell with a valid prior ``(h0, v0)`` by the frame's points ``z_k`` (variances
  ``r_k``): point k is an inlier when its Mahalanobis distance ``|z_k - h0| / sqrt(v0 + r_k)``
  is at most ``mahalanobis_threshold``; all inliers of the frame are fused in one step,
  ``1/v = 1/v0 + sum 1/r_k``, ``h = v (h0/v0 + sum z_k/r_k)``, which equals ETH's per-point
  Kalman update applied to each inlier in turn. Every outlier (above or below) is rejected and adds
  ``multi_height_noise`` to the cell variance: ETH's rule for a measurement from a *later* scan
  than the cell's data, which lets a persistently changed cell (moved object, odometry drift in
  z) grow uncertain until the gate opens or the cell is invalidated and re-initialised.
* initialisation of a cell with no valid prior: ETH's same-scan rule ("a higher point replaces,
  a lower one is ignored") keeps the upper surface. Here, order-independently: the highest point
  of the frame in the cell is the reference and the points within the gate of it
  (``z_k >= z_max - k sqrt(r_max + r_k)``) are fused; lower points are ignored (no noise).

Deviations from ``elevation_mapping``, chosen for a sparse 1-2 cm LiDAR and documented:

* The Mahalanobis distance uses the innovation variance ``v0 + r_k``; ETH divides by the map
  sigma only, which, floored at 3 mm, would reject most Mid-360 returns on a converged cell.
* "Same scan" means the same :meth:`ProbElevationMap.fuse` call (ETH: a ``scanning_duration``
  of 1 s). A point far above a cell that holds older data is therefore gated, not accepted.
* The gate set of a frame is decided against the prior (not the running estimate), which makes
  the result independent of point order.
* Not implemented: horizontal variances and the ellipse fusion of ETH's "fused map",
  visibility clean-up (ray tracing), robot-motion covariance propagation (replaced by the
  constant ``process_noise``). The output is the raw map, sampled at the nearest cell.

Bad input (each counted in :attr:`ProbElevationMap.stats`, nothing raises on the runtime path):

===========================  ===========================================================
non-finite points            dropped (``dropped_nonfinite``)
points outside range         dropped (``dropped_range``: distance to the sensor origin
                             outside [min_range, max_range])
points outside the window    dropped (``dropped_outside``)
clouds > max_points_per_frame  decimated by a uniform stride (``decimated_points``)
empty cloud                  a no-op: the map and the last time are untouched (``empty_frames``)
wrong shape / dtype          frame dropped (``bad_frames``)
timestamp <= last fused      frame dropped (``stale_frames``)
missing / non-finite pose    frame dropped (``no_pose_frames``); extraction returns an
(or |position| > 1e7 m)      all-invalid map (``no_pose_extractions``)
odometry jump > teleport_distance between fusions
                             map cleared and re-anchored at the new pose (``resets``)
===========================  ===========================================================

Threads: :meth:`fuse` and :meth:`extract` take one lock (numba kernels release the GIL), so an
extraction waits for at most one fusion in progress (unlike the rolling map's snapshots).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
from numba import njit

from omnistair.grid import GRID, GridSpec
from omnistair.perception.frames import FootFrame
from omnistair.perception.inputs import (FRAME_COUNTERS, FrameInputCfg, check_frame, frame_pose_ok, teleported,
                                         window_cells)
from omnistair.perception.local_map import LocalMap

@dataclass(frozen=True)
class ProbMapCfg(FrameInputCfg):
  """Probabilistic elevation map parameters (ETH defaults where ETH has one); the input limits
  come from :class:`~omnistair.perception.inputs.FrameInputCfg`, as the rolling map's."""

  resolution: float = 0.05
  """Cell size of the odometry-frame map (m)."""
  size: float = 8.0
  """Side of the square robot-centric rolling window in the odometry frame (m)."""
  range_sigma: float = 0.02
  """Range noise along the beam (m, 1 sigma): Livox Mid-360 <= 2 cm at 10 m."""
  range_sigma_per_m: float = 0.0
  """Range noise growth with distance (m per m)."""
  beam_constant: float = 0.0
  """Constant part of the across-beam sigma (m)."""
  beam_angle: float = 0.0026
  """Across-beam sigma per metre of range (rad): Mid-360 angular precision 0.15 deg."""
  attitude_sigma: float = 0.002
  """Odometry roll/pitch sigma (rad); adds (attitude_sigma * horizontal range)^2."""
  pose_sigma_z: float = 0.0
  """Odometry height sigma (m), added to every point."""
  mahalanobis_threshold: float = 2.5
  """Gate on |z - h| / sqrt(v + r) (ETH default 2.5)."""
  multi_height_noise: float = 9e-6
  """Variance added to a cell per rejected point (m^2; ETH default 0.003^2)."""
  min_variance: float = 9e-6
  """Floor of a fused cell variance (m^2; ETH default 0.003^2)."""
  max_variance: float = 9e-4
  """Cells whose predicted variance exceeds this are invalid (m^2; ETH default 0.03^2)."""
  process_noise: float = 1.8e-4
  """Height random-walk variance per second (m^2/s): a cell at min_variance turns invalid
  (max_variance - min_variance) / process_noise = 4.95 s after its last observation."""


def measurement_variance(points: np.ndarray, sensor_origin: np.ndarray,
                         cfg: ProbMapCfg = ProbMapCfg()) -> np.ndarray:
  """Height variance (m^2) of odometry-frame points [N, 3] seen from sensor_origin [3]; -> [N]."""
  p = np.asarray(points, np.float64)
  dv = p[:, :3] - np.asarray(sensor_origin, np.float64)[:3]
  d2 = (dv ** 2).sum(axis=1)
  dxy2 = dv[:, 0] ** 2 + dv[:, 1] ** 2
  uz2 = np.where(d2 > 0, dv[:, 2] ** 2 / np.where(d2 > 0, d2, 1.0), 1.0)
  d = np.sqrt(d2)
  s_beam = cfg.range_sigma + cfg.range_sigma_per_m * d
  s_rad = cfg.beam_constant + cfg.beam_angle * d
  return (s_beam ** 2 * uz2 + s_rad ** 2 * (1.0 - uz2) + cfg.attitude_sigma ** 2 * dxy2
          + cfg.pose_sigma_z ** 2)


# ------------------------------------------------------------------------------- numba kernels
# Per-call counters returned by _fuse_kernel, in this order.
_K_NONFINITE, _K_RANGE, _K_OUTSIDE, _K_GATED, _K_FUSED, _K_CELLS, _K_INIT, _K_INVALID = range(8)


@njit(cache=True, nogil=True)
def _fuse_kernel(pts, sx, sy, sz, ox, oy, n, res, t, params, height, var, tupd, stamp, slot,
                 frame_id):  # pragma: no cover - compiled
  """Gate and fuse one frame of odometry-frame points [N, >=3] into the rolling grid; -> counters [8]."""
  (rs0, rs1, bc, ba, att2, pz2, k_gate, mhn, min_var, max_var, q, rmin2, rmax2) = (
    params[0], params[1], params[2], params[3], params[4], params[5], params[6], params[7],
    params[8], params[9], params[10], params[11], params[12])
  cnt = np.zeros(8, np.int64)
  npts = pts.shape[0]
  ncell = n * n
  cap = min(npts, ncell)
  cells = np.empty(cap, np.int64)  # storage index of each touched cell
  acc = np.empty((cap, 7), np.float64)  # h0, v0 (inf: no prior), sum 1/r, sum z/r, z_max, r_max, n_rej
  p_slot = np.empty(npts, np.int32)
  p_z = np.empty(npts, np.float64)
  p_r = np.empty(npts, np.float64)
  m = 0
  nt = 0
  k2 = k_gate * k_gate
  # Pass 1: validate, locate, measurement variance, per-cell prior and highest point.
  for p in range(npts):
    x = np.float64(pts[p, 0])
    y = np.float64(pts[p, 1])
    z = np.float64(pts[p, 2])
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
      cnt[_K_NONFINITE] += 1
      continue
    dx = x - sx
    dy = y - sy
    dz = z - sz
    dxy2 = dx * dx + dy * dy
    d2 = dxy2 + dz * dz
    if d2 < rmin2 or d2 > rmax2:
      cnt[_K_RANGE] += 1
      continue
    fx = np.floor(x / res) - ox  # float: no int overflow for huge coordinates
    fy = np.floor(y / res) - oy
    if fx < 0.0 or fx >= n or fy < 0.0 or fy >= n:
      cnt[_K_OUTSIDE] += 1
      continue
    gx = int(fx) + ox
    gy = int(fy) + oy
    s = (gx % n) * n + (gy % n)
    d = math.sqrt(d2)
    uz2 = dz * dz / d2 if d2 > 0.0 else 1.0
    sb = rs0 + rs1 * d
    sr = bc + ba * d
    r = sb * sb * uz2 + sr * sr * (1.0 - uz2) + att2 * dxy2 + pz2
    if r < 1e-12:
      r = 1e-12
    if stamp[s] != frame_id:  # first point of this frame in the cell: set up its accumulator
      stamp[s] = frame_id
      slot[s] = nt
      cells[nt] = s
      v = np.float64(var[s])
      v0 = np.inf
      if math.isfinite(v):
        v0 = v + q * max(0.0, t - tupd[s])
        if v0 > max_var:
          v0 = np.inf
      acc[nt, 0] = height[s]
      acc[nt, 1] = v0
      acc[nt, 2] = 0.0
      acc[nt, 3] = 0.0
      acc[nt, 4] = z
      acc[nt, 5] = r
      acc[nt, 6] = 0.0
      nt += 1
    else:
      a = slot[s]
      if z > acc[a, 4]:
        acc[a, 4] = z
        acc[a, 5] = r
    p_slot[m] = slot[s]
    p_z[m] = z
    p_r[m] = r
    m += 1
  # Pass 2: Mahalanobis gate against the prior (or the frame's highest point) and accumulate.
  for p in range(m):
    a = p_slot[p]
    z = p_z[p]
    r = p_r[p]
    v0 = acc[a, 1]
    if v0 < np.inf:
      e = z - acc[a, 0]
      ok = e * e <= k2 * (v0 + r)
    else:
      e = acc[a, 4] - z
      ok = e <= 0.0 or e * e <= k2 * (acc[a, 5] + r)
    if ok:
      acc[a, 2] += 1.0 / r
      acc[a, 3] += z / r
      cnt[_K_FUSED] += 1
    else:
      acc[a, 6] += 1.0
      cnt[_K_GATED] += 1
  # Pass 3: one Kalman update per touched cell.
  for a in range(nt):
    s = cells[a]
    h0 = acc[a, 0]
    v0 = acc[a, 1]
    w = acc[a, 2]
    if v0 < np.inf:
      info = 1.0 / v0 + w
      h = (h0 / v0 + acc[a, 3]) / info
      v = 1.0 / info + acc[a, 6] * mhn
    else:
      h = acc[a, 3] / w
      v = 1.0 / w
      cnt[_K_INIT] += 1
    if v < min_var:
      v = min_var
    cnt[_K_CELLS] += 1
    if v > max_var:
      var[s] = np.inf
      cnt[_K_INVALID] += 1
    else:
      height[s] = h
      var[s] = v
      tupd[s] = t
  return cnt


@njit(cache=True, nogil=True)
def _extract_kernel(lx, ly, fx, fy, fz, c, s_, ox, oy, n, res, t, q, max_var, height, var, tupd,
                    out_h, out_inv, out_v):  # pragma: no cover - compiled
  """Sample the nearest map cell at each foot-frame cell centre; returns the valid count."""
  nvalid = 0
  for k in range(lx.shape[0]):
    wx = fx + c * lx[k] - s_ * ly[k]
    wy = fy + s_ * lx[k] + c * ly[k]
    gx = np.floor(wx / res) - ox
    gy = np.floor(wy / res) - oy
    out_h[k] = 0.0
    out_inv[k] = True
    out_v[k] = np.inf
    if gx < 0.0 or gx >= n or gy < 0.0 or gy >= n:
      continue
    s = ((int(gx) + ox) % n) * n + ((int(gy) + oy) % n)
    v = np.float64(var[s])
    if not math.isfinite(v):
      continue
    v = v + q * max(0.0, t - tupd[s])
    if v > max_var:
      continue
    out_h[k] = height[s] - fz
    out_inv[k] = False
    out_v[k] = v
    nvalid += 1
  return nvalid


# ------------------------------------------------------------------------------------- the map
_COUNTERS = FRAME_COUNTERS + ("gated", "cells_initialized", "cells_invalidated", "cells_scrolled_out")


class ProbElevationMap:
  """Per-cell Kalman elevation map in a rolling odometry-frame window; ``fuse`` then ``extract``."""

  def __init__(self, cfg: ProbMapCfg = ProbMapCfg(), grid: GridSpec = GRID):
    self.cfg = cfg
    self.grid = grid
    self._n = n = window_cells(cfg.size, cfg.resolution)
    self._height = np.zeros((n, n), np.float32)  # [n, n] m, odometry frame
    self._var = np.full((n, n), np.inf, np.float32)  # [n, n] m^2, inf = no data
    self._tupd = np.zeros((n, n), np.float64)  # [n, n] s, time the variance refers to
    self._stamp = np.full(n * n, -1, np.int64)  # [n*n] frame id of the last touch (scratch)
    self._slot = np.zeros(n * n, np.int32)  # [n*n] accumulator slot in the current frame (scratch)
    c = cfg
    self._params = np.array([
      c.range_sigma, c.range_sigma_per_m, c.beam_constant, c.beam_angle, c.attitude_sigma ** 2,
      c.pose_sigma_z ** 2, c.mahalanobis_threshold, c.multi_height_noise, c.min_variance,
      c.max_variance, c.process_noise, c.min_range ** 2, c.max_range ** 2], np.float64)
    ctr = grid.centers_xy().reshape(-1, 2)  # [NX*NY, 2] foot-frame cell centres
    self._lx = np.ascontiguousarray(ctr[:, 0])
    self._ly = np.ascontiguousarray(ctr[:, 1])
    self._lock = threading.Lock()
    self._origin: tuple[int, int] | None = None  # global index of the window's first cell (x, y)
    self._last_t = -math.inf
    self._last_base: np.ndarray | None = None
    self._frame_id = 0
    self.stats: dict[str, int] = {k: 0 for k in _COUNTERS}

  @property
  def n_cells(self) -> int:
    """Cells per side of the rolling window."""
    return self._n

  @property
  def last_t(self) -> float:
    """Time of the last fused frame (-inf before the first)."""
    return self._last_t

  def memory_bytes(self) -> int:
    """Bytes held by the map layers and the per-cell scratch (fixed at construction)."""
    arrays = (self._height, self._var, self._tupd, self._stamp, self._slot, self._lx, self._ly,
              self._params)
    return int(sum(a.nbytes for a in arrays))

  def warmup(self) -> None:
    """Compile (or load from the on-disk cache) every kernel on a throwaway map, as
    :meth:`RollingMap.warmup <omnistair.perception.rolling_map.RollingMap.warmup>` does."""
    scratch = ProbElevationMap(ProbMapCfg(size=1.0), self.grid)
    scratch.fuse(np.array([[0.1, 0.1, 0.0]]), np.array([0.0, 0.0, 1.0]), np.zeros(3), 1.0)
    scratch.extract(FootFrame(0.0, 0.0, 0.0, 0.0), 1.0)

  def reset(self) -> None:
    """Forget every cell (re-anchoring); counted in ``stats['resets']``."""
    with self._lock:
      self._clear()
      self.stats["resets"] += 1

  def _clear(self) -> None:
    self._var.fill(np.inf)
    self._origin = None
    self._last_base = None

  # ---------------------------------------------------------------- fusion
  def fuse(self, points: np.ndarray, sensor_origin: np.ndarray, base_pos: np.ndarray, t: float) -> dict:
    """Fuse one cloud of odometry-frame points [N, 3] observed at time t; returns this frame's counters."""
    with self._lock:
      return self._fuse(points, sensor_origin, base_pos, t)

  def _fuse(self, points, sensor_origin, base_pos, t) -> dict:
    c, st = self.cfg, self.stats
    out = {"status": "ok", "points_in": 0, "points_fused": 0, "gated": 0, "dropped_nonfinite": 0,
           "dropped_range": 0, "dropped_outside": 0, "decimated_points": 0, "cells_updated": 0,
           "cells_initialized": 0, "cells_invalidated": 0, "cells_scrolled_out": 0}
    status, fr = check_frame(points, sensor_origin, base_pos, t, self._last_t, c, st)
    if fr is None:
      return {**out, "status": status}
    pts, origin, base, tf, n_in = fr.points, fr.origin, fr.base, fr.t, fr.n_in
    if n_in == 0:
      st["empty_frames"] += 1
      out["status"] = "empty"
      return out
    st["points_in"] += n_in
    out["points_in"] = n_in
    out["decimated_points"] = fr.decimated
    if teleported(base, self._last_base, c, st):
      self._clear()
      out["status"] = "reset"
    out["cells_scrolled_out"] = self._recentre(base)
    self._frame_id += 1
    k = _fuse_kernel(pts, origin[0], origin[1], origin[2], self._origin[0], self._origin[1], self._n,
                     c.resolution, tf, self._params, self._height.reshape(-1), self._var.reshape(-1),
                     self._tupd.reshape(-1), self._stamp, self._slot, self._frame_id)
    self._last_t = tf
    self._last_base = base
    out.update(points_fused=int(k[_K_FUSED]), gated=int(k[_K_GATED]),
               dropped_nonfinite=int(k[_K_NONFINITE]), dropped_range=int(k[_K_RANGE]),
               dropped_outside=int(k[_K_OUTSIDE]), cells_updated=int(k[_K_CELLS]),
               cells_initialized=int(k[_K_INIT]), cells_invalidated=int(k[_K_INVALID]))
    for key in ("points_fused", "gated", "dropped_nonfinite", "dropped_range", "dropped_outside",
                "cells_initialized", "cells_invalidated", "cells_scrolled_out"):
      st[key] += out[key]
    st["fused_frames"] += 1
    return out

  def _recentre(self, base: np.ndarray) -> int:
    """Move the window origin to the base; clears the rows/columns that scroll out, returns cells cleared."""
    n, res = self._n, self.cfg.resolution
    new = (int(math.floor(base[0] / res)) - n // 2, int(math.floor(base[1] / res)) - n // 2)
    old = self._origin
    self._origin = new
    if old is None:
      return 0
    dx, dy = new[0] - old[0], new[1] - old[1]
    if dx == 0 and dy == 0:
      return 0
    var = self._var
    if abs(dx) >= n or abs(dy) >= n:
      cleared = int(np.isfinite(var).sum())
      var.fill(np.inf)
      return cleared
    cleared = 0
    if dx:
      rows = (np.arange(old[0], new[0]) if dx > 0 else np.arange(new[0] + n, old[0] + n)) % n
      cleared += int(np.isfinite(var[rows]).sum())
      var[rows] = np.inf
    if dy:
      cols = (np.arange(old[1], new[1]) if dy > 0 else np.arange(new[1] + n, old[1] + n)) % n
      cleared += int(np.isfinite(var[:, cols]).sum())
      var[:, cols] = np.inf
    return cleared

  # ---------------------------------------------------------------- extraction
  def extract(self, frame: FootFrame, t: float, base_pos: np.ndarray | None = None) -> LocalMap:
    """The 28 x 20 foot-frame map at time t (nearest odometry-frame cell; heights relative to frame.z).

    Variances are predicted to t before the validity test; ``info['variance']`` holds them
    (float32 [NX, NY], inf where invalid). ``base_pos`` is unused (the rolling map's signature).
    """
    g = self.grid
    with self._lock:
      self.stats["extractions"] += 1
      if not frame_pose_ok(frame, t):
        self.stats["no_pose_extractions"] += 1
        return LocalMap.empty(0.0, status="no_pose")
      fx, fy, fz, yaw, tf = (float(v) for v in (frame.x, frame.y, frame.z, frame.yaw, t))
      if self._origin is None:
        return LocalMap.empty(tf, status="empty", version=-1)
      m = g.nx * g.ny
      h = np.empty(m, np.float32)
      inv = np.empty(m, np.bool_)
      v = np.empty(m, np.float32)
      nvalid = _extract_kernel(self._lx, self._ly, fx, fy, fz, math.cos(yaw), math.sin(yaw),
                               self._origin[0], self._origin[1], self._n, self.cfg.resolution, tf,
                               self.cfg.process_noise, self.cfg.max_variance, self._height.reshape(-1),
                               self._var.reshape(-1), self._tupd.reshape(-1), h, inv, v)
      info = {"status": "ok", "version": self._frame_id, "fusion_t": self._last_t,
              "n_valid": int(nvalid), "variance": v.reshape(g.shape)}
    return LocalMap(h.reshape(g.shape), inv.reshape(g.shape), tf, info)

  def cell(self, x: float, y: float, t: float | None = None) -> tuple[float, float]:
    """(height, variance predicted to t) of the odometry-frame cell holding (x, y); (nan, inf) if none."""
    with self._lock:
      if self._origin is None:
        return math.nan, math.inf
      n, res = self._n, self.cfg.resolution
      gx, gy = math.floor(x / res), math.floor(y / res)
      if not (0 <= gx - self._origin[0] < n and 0 <= gy - self._origin[1] < n):
        return math.nan, math.inf
      i, j = gx % n, gy % n
      v = float(self._var[i, j])
      if not math.isfinite(v):
        return math.nan, math.inf
      if t is not None:
        v += self.cfg.process_noise * max(0.0, float(t) - float(self._tupd[i, j]))
      return float(self._height[i, j]), v

"""Spatiotemporal rolling point-cloud map (paper Sec. III-B-1), numpy + numba only.

Storage: a robot-centric rolling grid of ``column_resolution`` columns over ``window_size`` m
in the odometry frame (circular indexing: scrolling costs nothing, a column that scrolls out is
recycled the next time a point lands in it). Each column holds ``slots_per_column`` points
(x, y, z, time of last observation, merge count). A new point within ``merge_dz`` of a live slot's
height refines it (running mean, capped at ``max_merge_count``); otherwise it takes the oldest
slot. Memory is fixed at construction.

Confidence: ``c = exp(-age / tau)``; points with ``c < min_confidence`` are removed.
Self-protection zone Z_safe: points inside the vertical cylinder of radius ``protect_radius``
under the base (from the base height down ``protect_depth``) have their confidence locked to 1
(their observation time is refreshed at every fusion, and they are kept at extraction).

Two rates, asynchronous: :meth:`RollingMap.fuse` (10 Hz) updates the grid under a lock and then
publishes an immutable :class:`MapSnapshot` of the points within ``snapshot_radius`` of the base
by swapping one reference. :meth:`RollingMap.extract` (>= 50 Hz) reads whichever snapshot is
current, never takes the lock, and rasterizes it for the latest pose, so it never waits on a
fusion in progress and never sees a half-written map.

Bad input (each counted in :attr:`RollingMap.stats`, none raises on the runtime path):

===========================  ===========================================================
non-finite points            dropped (``dropped_nonfinite``)
points outside range         dropped (``dropped_range``: distance to the sensor origin
                             outside [min_range, max_range])
points above the terrain band  dropped (``dropped_overhead``: higher than ``max_rise + max_rise_slope
                             * d`` above the soles, d the horizontal distance to the base; ceilings,
                             door lintels, a flight overhead, table tops and rails near the robot)
points outside the window    dropped (``dropped_outside``)
clouds > max_points_per_frame  decimated by a uniform stride (``decimated_points``)
empty cloud                  a no-op fusion that still refreshes the snapshot (``empty_frames``)
wrong shape / dtype          frame dropped (``bad_frames``); extra columns (intensity) ignored
timestamp <= last fused      frame dropped (``stale_frames``)
missing / non-finite pose    frame dropped (``no_pose_frames``); extraction returns an
                             all-invalid map (``no_pose_extractions``)
odometry jump > teleport_distance between fusions
                             map cleared and re-anchored at the new pose (``resets``)
===========================  ===========================================================
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from omnistair.grid import GRID, GridSpec
from omnistair.perception.cell_statistics import STAT_LEVEL, STAT_MAX, STAT_MEDIAN, STAT_TOP
from omnistair.perception.fusion import EMPTY_KEY, expire_rows, fuse_points
from omnistair.perception.frames import G1_NOMINAL_BASE_HEIGHT, FootFrame
from omnistair.perception.inputs import (FRAME_COUNTERS, FrameInputCfg, check_frame, finite_vector, frame_pose_ok,
                                         teleported, window_cells)
from omnistair.perception.local_map import LocalMap
from omnistair.perception.rasterize import rasterize
from omnistair.perception.snapshot import gather_snapshot


CELL_STATISTICS = {"top": STAT_TOP, "level": STAT_LEVEL, "median": STAT_MEDIAN, "max": STAT_MAX}


@dataclass(frozen=True)
class RollingMapCfg(FrameInputCfg):
  """Rolling map parameters (defaults used by the demo, the benches and data generation); the
  input limits come from :class:`~omnistair.perception.inputs.FrameInputCfg`."""

  column_resolution: float = 0.025
  """Storage column size (m); 4 columns per 0.05 m output cell."""
  window_size: float = 8.0
  """Side of the square robot-centric window kept in memory (m)."""
  slots_per_column: int = 4
  merge_dz: float = 0.04
  """A return within this height of a live slot refines that slot (m)."""
  max_merge_count: int = 8
  tau: float = 1.5
  """Confidence decay time constant (s): c = exp(-age / tau)."""
  min_confidence: float = 0.05
  """Points below this confidence are removed (age > tau * ln(1 / 0.05) = 4.5 s)."""
  protect_radius: float = 0.75
  """Radius of the self-protection cylinder Z_safe under the base (m). The inverted head-mounted
  Mid-360 cannot see the ground closer than 0.94-1.21 m, so this keeps the inner part of that blind
  disc (where the feet go) and lets the rest decay normally."""
  protect_depth: float = 1.3
  """Depth of Z_safe below the base origin (m)."""
  snapshot_radius: float = 1.3
  """Points within this distance of the base are published for extraction (m)."""
  expire_rows_per_fusion: int = 40
  """Column rows swept for expired points at each fusion (the whole window every W/40 fusions)."""
  max_points_per_cell: int = 32
  """Points kept per output cell for the cell statistic."""
  cell_statistic: str = "top"
  """'top' (default), 'level', 'median' or 'max' of the supported points of a cell (see docs/perception.md)."""
  level_gap: float = 0.03
  """'level' and 'top': a jump above this between sorted heights starts a new level (m)."""
  floating_step: float | None = 0.3
  """'top': a surface the robot cannot reach by steps of at most this (m) with air beneath it (a table top,
  a rail over the floor) reads the level beneath (``floating_surfaces.drop_floating``); None keeps it."""
  max_rise: float | None = 0.3
  """Terrain band: returns higher than ``max_rise + max_rise_slope * d`` above the soles (d: horizontal
  distance to the base, m) are structure overhead, not terrain, and are dropped at fusion (``dropped_overhead``);
  None keeps every height."""
  max_rise_slope: float = 0.9
  """Terrain band: its rise per metre from the base (0.9: steeper than any stair, 0.2 m risers on 0.25 m treads
  rise 0.8)."""
  base_height: float = G1_NOMINAL_BASE_HEIGHT
  """Base origin above the soles (m): the band's soles are at the fused base height minus this."""

  def __post_init__(self):
    if self.cell_statistic not in CELL_STATISTICS:
      raise ValueError(f"cell_statistic must be one of {tuple(CELL_STATISTICS)}, got {self.cell_statistic!r}")
    if self.max_rise is not None and not (math.isfinite(self.max_rise) and self.max_rise >= 0.0):
      raise ValueError(f"max_rise must be a height >= 0 in m (or None: no terrain band), got {self.max_rise!r}")
    if self.floating_step is not None and not (math.isfinite(self.floating_step) and self.floating_step > 0.0):
      raise ValueError(f"floating_step must be a step > 0 in m (or None), got {self.floating_step!r}")
    for name in ("max_rise_slope", "base_height"):
      v = getattr(self, name)
      if not (math.isfinite(v) and v >= 0.0):
        raise ValueError(f"{name} must be a finite value >= 0, got {v!r}")


@dataclass(frozen=True)
class MapSnapshot:
  """Immutable published state: live points near the base at fusion time ``t``."""

  xyz: np.ndarray  # [M, 3] float32, odometry frame
  t_obs: np.ndarray  # [M] float64, time of last observation
  count: np.ndarray  # [M] int16, merged returns
  protected: np.ndarray  # [M] bool, inside Z_safe at fusion time
  t: float
  base_pos: np.ndarray  # [3]
  version: int

  def confidence(self, t: float, tau: float) -> np.ndarray:
    """Confidence of every point at time t, [M]."""
    c = np.exp(-np.maximum(0.0, t - self.t_obs) / tau)
    return np.where(self.protected, 1.0, c)


def sensor_to_odom(points_sensor: np.ndarray, sensor_pos: np.ndarray, sensor_mat: np.ndarray) -> np.ndarray:
  """Sensor-frame points [N, 3] expressed in the odometry frame given the sensor pose."""
  return np.asarray(points_sensor, np.float64) @ np.asarray(sensor_mat).T + np.asarray(sensor_pos)


class RollingMap:
  """The rolling point-cloud map: ``fuse`` at 10 Hz, ``extract`` at >= 50 Hz from any thread."""

  def __init__(self, cfg: RollingMapCfg = RollingMapCfg(), grid: GridSpec = GRID):
    self.cfg = cfg
    self.grid = grid
    self._w = w = window_cells(cfg.window_size, cfg.column_resolution)
    k = cfg.slots_per_column
    self._col_gx = np.full((w, w), EMPTY_KEY, np.int64)
    self._col_gy = np.full((w, w), EMPTY_KEY, np.int64)
    self._slot_xyz = np.zeros((w, w, k, 3), np.float32)
    self._slot_t = np.full((w, w, k), -np.inf)
    self._slot_n = np.zeros((w, w, k), np.int16)
    self._lock = threading.Lock()
    self._snapshot: MapSnapshot | None = None
    self._last_t = -math.inf
    self._last_base: np.ndarray | None = None
    self._expire_row = 0
    self.stats: dict[str, int] = {k: 0 for k in FRAME_COUNTERS + ("dropped_overhead",)}

  @property
  def max_age(self) -> float:
    """Age (s) at which confidence falls below ``min_confidence``."""
    return self.cfg.tau * math.log(1.0 / self.cfg.min_confidence)

  @property
  def snapshot(self) -> MapSnapshot | None:
    return self._snapshot

  def memory_bytes(self) -> int:
    """Bytes held by the map storage and the current snapshot."""
    arrays = (self._col_gx, self._col_gy, self._slot_xyz, self._slot_t, self._slot_n)
    snap = self._snapshot
    extra = 0 if snap is None else sum(a.nbytes for a in (snap.xyz, snap.t_obs, snap.count, snap.protected))
    return int(sum(a.nbytes for a in arrays) + extra)

  def warmup(self) -> None:
    """Compile (or load from the on-disk cache) every kernel on a throwaway map, so the first real
    fusion and extraction run at full speed."""
    scratch = RollingMap(RollingMapCfg(window_size=1.0, max_rise=None), self.grid)
    pts = np.array([[0.1, 0.1, 0.0], [0.1, 0.1, 0.0]])
    for t, dtype in ((1.0, np.float32), (2.0, np.float64)):
      scratch.fuse(pts.astype(dtype), np.array([0.0, 0.0, 1.0]), np.zeros(3), t)
    scratch.extract(FootFrame(0.0, 0.0, 0.0, 0.0), 2.0, np.zeros(3))

  def reset(self) -> None:
    """Forget every point (re-anchoring)."""
    with self._lock:
      self._clear()

  def _clear(self) -> None:
    self._col_gx.fill(EMPTY_KEY)
    self._col_gy.fill(EMPTY_KEY)
    self._slot_t.fill(-np.inf)
    self._slot_n.fill(0)
    self._snapshot = None
    self._last_base = None

  # ---------------------------------------------------------------- fusion (10 Hz)
  def fuse(self, points: np.ndarray, sensor_origin: np.ndarray, base_pos: np.ndarray, t: float) -> dict[str, int]:
    """Fuse one cloud of odometry-frame points [N, 3] observed at time t; returns this frame's counters."""
    with self._lock:
      return self._fuse(points, sensor_origin, base_pos, t)

  def _fuse(self, points, sensor_origin, base_pos, t) -> dict[str, int]:
    c, st = self.cfg, self.stats
    out = {"accepted": 0, "dropped": 0}
    status, fr = check_frame(points, sensor_origin, base_pos, t, self._last_t, c, st)
    if fr is None:
      return {**out, "status": status}
    if teleported(fr.base, self._last_base, c, st):
      self._clear()
      out["status"] = "reset"
    t, base, origin, pts, n_in = fr.t, fr.base, fr.origin, fr.points, fr.n_in
    self._last_t = t
    self._last_base = base
    st["points_in"] += n_in
    if n_in == 0:
      st["empty_frames"] += 1
    res = c.column_resolution
    cgx, cgy = int(math.floor(base[0] / res)), int(math.floor(base[1] / res))
    t_exp = t - self.max_age
    max_rise = math.inf if c.max_rise is None else c.max_rise
    n_bad, n_range, n_over, n_out = fuse_points(
      pts, origin, c.min_range ** 2, c.max_range ** 2, t, cgx, cgy, self._col_gx,
      self._col_gy, self._slot_xyz, self._slot_t, self._slot_n, res, c.merge_dz, c.max_merge_count, t_exp,
      base[0], base[1], base[2] - c.base_height, max_rise, c.max_rise_slope ** 2)
    st["dropped_nonfinite"] += n_bad
    st["dropped_range"] += n_range
    st["dropped_overhead"] += n_over
    st["dropped_outside"] += n_out
    accepted = pts.shape[0] - n_bad - n_range - n_over - n_out
    st["points_fused"] += accepted
    st["fused_frames"] += 1
    rows = min(c.expire_rows_per_fusion, self._w)
    expire_rows(self._expire_row, rows, self._slot_t, t_exp)
    self._expire_row = (self._expire_row + rows) % self._w
    self._publish(cgx, cgy, base, t, t_exp)
    out["accepted"] = accepted
    out["dropped"] = n_in - accepted
    out.setdefault("status", "ok")
    return out

  def _publish(self, cgx, cgy, base, t, t_exp) -> None:
    c = self.cfg
    xyz, t_obs, cnt, prot = gather_snapshot(
      cgx, cgy, base[0], base[1], base[2], t, self._col_gx, self._col_gy, self._slot_xyz,
      self._slot_t, self._slot_n, c.column_resolution, c.snapshot_radius, t_exp,
      c.protect_radius, c.protect_depth)
    for a in (xyz, t_obs, cnt, prot):
      a.setflags(write=False)
    version = 0 if self._snapshot is None else self._snapshot.version + 1
    self._snapshot = MapSnapshot(xyz, t_obs, cnt, prot, t, base.copy(), version)  # atomic swap

  # ---------------------------------------------------------------- extraction (>= 50 Hz)
  def extract(self, frame: FootFrame, t: float, base_pos: np.ndarray | None = None) -> LocalMap:
    """Rasterize the current snapshot into the 28 x 20 foot-frame grid for the pose at time t.

    ``base_pos`` (odometry frame) places the protection zone at the current base; it defaults
    to the foot-frame origin raised by the base height of the last fusion.
    """
    self.stats["extractions"] += 1
    snap = self._snapshot  # one read of one reference: a consistent snapshot
    if not frame_pose_ok(frame, t):
      self.stats["no_pose_extractions"] += 1
      return LocalMap.empty(0.0, status="no_pose")
    if snap is None:
      return LocalMap.empty(float(t), status="empty", version=-1)
    base = finite_vector(base_pos, 3)
    if base is None:
      base = np.array([frame.x, frame.y, snap.base_pos[2]])
    c, g = self.cfg, self.grid
    height, invalid, conf, offset = rasterize(
      snap.xyz, snap.t_obs, snap.count, snap.protected, frame.x, frame.y, frame.z,
      math.cos(frame.yaw), math.sin(frame.yaw), float(t), c.tau, c.min_confidence,
      base[0], base[1], base[2], c.protect_radius, c.protect_depth, g.nx, g.ny, g.resolution,
      g.x_min, g.y_min, c.max_points_per_cell, CELL_STATISTICS[c.cell_statistic], c.level_gap,
      0.0 if c.floating_step is None else c.floating_step)
    info = {"status": "ok", "version": snap.version, "snapshot_t": snap.t, "n_points": int(snap.xyz.shape[0]),
            "confidence": conf.astype(np.float32), "cell_offset": offset}
    return LocalMap(height, invalid, float(t), info)

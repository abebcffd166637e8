"""Input checks and window geometry shared by every map producer (rolling map, probabilistic baseline).

Nothing here raises on bad input: a frame that cannot be used is dropped and counted in the
producer's ``stats``; the caller decides what a drop means for its own state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FRAME_COUNTERS = ("frames", "fused_frames", "points_in", "points_fused", "dropped_nonfinite", "dropped_range",
                  "dropped_outside", "decimated_points", "empty_frames", "bad_frames", "stale_frames",
                  "no_pose_frames", "resets", "extractions", "no_pose_extractions")
"""Counters every map producer keeps in ``stats`` (:func:`check_frame` increments some of them)."""

@dataclass(frozen=True)
class FrameInputCfg:
  """Limits on incoming clouds and poses, shared by every map producer's config."""

  min_range: float = 0.1
  """Returns closer to the sensor origin than this are dropped (m)."""
  max_range: float = 40.0
  """Returns farther than this are dropped (m; Mid-360: 40 m at 10 % reflectivity)."""
  max_points_per_frame: int = 200_000
  """Larger clouds are decimated by a uniform stride."""
  teleport_distance: float = 1.0
  """A base jump larger than this between two fusions re-anchors (clears) the map (m)."""


POSE_LIMIT = 1e7
"""Positions beyond this magnitude (m) are treated as a missing pose."""


def finite_vector(v, n: int) -> np.ndarray | None:
  """v as a float64 [n] vector, or None when missing, mis-sized, non-finite or absurdly large."""
  if v is None:
    return None
  try:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
  except (TypeError, ValueError):
    return None
  if a.shape[0] != n or not np.all(np.isfinite(a)) or np.any(np.abs(a) > POSE_LIMIT):
    return None
  return a


def finite_scalar(v) -> float | None:
  """v as a finite float, or None."""
  try:
    f = float(v)
  except (TypeError, ValueError):
    return None
  return f if math.isfinite(f) else None


def frame_pose_ok(frame, t) -> bool:
  """True when a foot frame and a time are usable for extraction."""
  vals = [finite_scalar(v) for v in (frame.x, frame.y, frame.z, frame.yaw, t)]
  return all(v is not None for v in vals) and max(abs(vals[0]), abs(vals[1])) <= POSE_LIMIT


@dataclass(frozen=True)
class CheckedFrame:
  points: np.ndarray  # [N, >=3] float32/float64, C-contiguous, at most max_points rows
  origin: np.ndarray  # [3]
  base: np.ndarray  # [3]
  t: float
  n_in: int
  decimated: int


def check_frame(points, sensor_origin, base_pos, t, last_t: float, cfg: FrameInputCfg,
                stats: dict) -> tuple[str, CheckedFrame | None]:
  """Validate one cloud (counted in ``stats["frames"]``); returns ("ok", frame) or (status, None) with
  the drop counted in stats.

  Statuses: ``no_pose`` (sensor origin, base position or time missing / non-finite),
  ``stale`` (t <= last_t), ``bad_shape`` (not an [N, >=3] numeric array). Extra columns (e.g.
  intensity) are allowed and ignored. Clouds over ``cfg.max_points_per_frame`` are decimated by a
  uniform stride (counted in ``decimated_points``).
  """
  stats["frames"] += 1
  max_points = cfg.max_points_per_frame
  origin = finite_vector(sensor_origin, 3)
  base = finite_vector(base_pos, 3)
  tf = finite_scalar(t)
  if origin is None or base is None or tf is None:
    stats["no_pose_frames"] += 1
    return "no_pose", None
  if tf <= last_t:
    stats["stale_frames"] += 1
    return "stale", None
  try:
    pts = np.asarray(points)
    if pts.dtype != np.float32 and pts.dtype != np.float64:
      pts = pts.astype(np.float64)
  except (TypeError, ValueError):
    pts = None
  if pts is not None and pts.size == 0:
    pts = pts.reshape(0, 3)
  if pts is None or pts.ndim != 2 or pts.shape[1] < 3:
    stats["bad_frames"] += 1
    return "bad_shape", None
  n_in = pts.shape[0]
  decimated = 0
  if n_in > max_points:
    pts = pts[::int(math.ceil(n_in / max_points))]
    decimated = n_in - pts.shape[0]
    stats["decimated_points"] += decimated
  return "ok", CheckedFrame(np.ascontiguousarray(pts), origin, base, tf, n_in, decimated)


def window_cells(size: float, cell: float) -> int:
  """Cells per side of a square rolling window of side ``size`` (m) in cells of ``cell`` (m), rounded to
  an even count."""
  n = int(round(size / cell))
  return n + n % 2


def teleported(base: np.ndarray, last_base: np.ndarray | None, cfg: FrameInputCfg, stats: dict) -> bool:
  """True when the base moved farther than ``cfg.teleport_distance`` in x-y since the last fusion: the
  producer clears its map (counted in ``stats["resets"]``)."""
  jump = last_base is not None and math.hypot(base[0] - last_base[0], base[1] - last_base[1]) > cfg.teleport_distance
  stats["resets"] += jump
  return jump

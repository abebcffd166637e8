"""Odometry history: the base pose at any recent time, interpolated between samples (numpy only).

A cloud is fused with the pose at its own stamp, not the newest one: between two samples the position
is interpolated linearly and the orientation by slerp; past the newest sample the newest pose is held
for up to ``max_hold_s``; earlier than the oldest kept sample (``capacity`` samples) there is no pose.
Non-finite samples and samples not newer than the last one are dropped and counted in :attr:`stats`.
"""

from __future__ import annotations

import numpy as np


def slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> np.ndarray:
  """Spherical interpolation of unit quaternions (w, x, y, z) at u in [0, 1], the short way."""
  q0 = np.asarray(q0, np.float64)
  q1 = np.asarray(q1, np.float64)
  d = float(q0 @ q1)
  if d < 0.0:
    q1, d = -q1, -d
  if d > 0.9995:  # nearly parallel: normalized lerp
    q = q0 + u * (q1 - q0)
  else:
    th = np.arccos(d)
    q = (np.sin((1 - u) * th) * q0 + np.sin(u * th) * q1) / np.sin(th)
  return q / np.linalg.norm(q)


class OdometryBuffer:
  """The last ``capacity`` odometry samples of the base, queried at any time."""

  def __init__(self, capacity: int = 256, max_hold_s: float = 0.05):
    self.capacity = int(capacity)
    self.max_hold_s = float(max_hold_s)
    self._t = np.full(self.capacity, np.nan)
    self._pos = np.zeros((self.capacity, 3))
    self._quat = np.zeros((self.capacity, 4))
    self._n = 0
    self.stats = {"samples": 0, "dropped_nonfinite": 0, "dropped_out_of_order": 0, "no_pose": 0}

  @property
  def newest_t(self) -> float | None:
    return float(self._t[self._n - 1]) if self._n else None

  def newest(self) -> tuple[float, np.ndarray, np.ndarray] | None:
    """(t, pos, quat) of the newest sample."""
    if not self._n:
      return None
    k = self._n - 1
    return float(self._t[k]), self._pos[k].copy(), self._quat[k].copy()

  def add(self, t: float, pos: np.ndarray, quat: np.ndarray) -> bool:
    """Append a sample; returns False (and counts it) when it was dropped."""
    pos = np.asarray(pos, np.float64).reshape(-1)
    quat = np.asarray(quat, np.float64).reshape(-1)
    if pos.shape != (3,) or quat.shape != (4,) or not (np.isfinite(t) and np.isfinite(pos).all()
                                                       and np.isfinite(quat).all()) or np.linalg.norm(quat) < 1e-6:
      self.stats["dropped_nonfinite"] += 1
      return False
    if self._n and t <= self._t[self._n - 1]:
      self.stats["dropped_out_of_order"] += 1
      return False
    if self._n == self.capacity:
      self._t[:-1], self._pos[:-1], self._quat[:-1] = self._t[1:], self._pos[1:], self._quat[1:]
      self._n -= 1
    k = self._n
    self._t[k], self._pos[k], self._quat[k] = t, pos, quat / np.linalg.norm(quat)
    self._n += 1
    self.stats["samples"] += 1
    return True

  def pose_at(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(pos [3], quat [4]) of the base at time t, or None (counted) when the history does not cover t."""
    n = self._n
    if n == 0 or not np.isfinite(t) or t < self._t[0] or t > self._t[n - 1] + self.max_hold_s:
      self.stats["no_pose"] += 1
      return None
    if t >= self._t[n - 1]:
      return self._pos[n - 1].copy(), self._quat[n - 1].copy()
    k = int(np.searchsorted(self._t[:n], t, side="right"))  # t in [t[k-1], t[k])
    t0, t1 = self._t[k - 1], self._t[k]
    u = float((t - t0) / (t1 - t0))
    return (self._pos[k - 1] + u * (self._pos[k] - self._pos[k - 1]),
            slerp(self._quat[k - 1], self._quat[k], u))

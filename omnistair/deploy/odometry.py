"""Odometry history: the base pose at any recent time, interpolated between samples (numpy only).

A cloud is fused with the pose at its own stamp, not the newest one: between two samples the position
is interpolated linearly and the orientation by slerp; past the newest sample the newest pose is held
for up to ``max_hold_s``; earlier than the oldest kept sample (``capacity`` samples), or between two
samples more than ``max_gap_s`` apart, there is no pose.
Non-finite samples and samples not newer than the last one are dropped and counted in :attr:`stats`.

:func:`poses_at` is the interpolation itself, vectorized over query times; the onboard buffer and the
recording replay (:mod:`omnistair.replay`, also for deskewing) both use it.
"""

from __future__ import annotations

import numpy as np


def poses_at(t: np.ndarray, pos: np.ndarray, quat: np.ndarray, at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """Positions [K, 3] (linear) and unit quaternions [K, 4] (slerp, the short way) at times ``at`` [K] of a
  trajectory sampled at increasing times ``t`` [M] (pos [M, 3], unit quat [M, 4] wxyz); held at the ends."""
  t, pos, quat, at = (np.asarray(a, np.float64) for a in (t, pos, quat, at))
  if len(t) == 1:
    return np.repeat(pos, len(at), 0), np.repeat(quat, len(at), 0)
  k = np.clip(np.searchsorted(t, at, side="right"), 1, len(t) - 1)  # at in [t[k-1], t[k])
  u = np.clip((at - t[k - 1]) / np.maximum(t[k] - t[k - 1], 1e-12), 0.0, 1.0)[:, None]
  return pos[k - 1] + u * (pos[k] - pos[k - 1]), _slerp_rows(quat[k - 1], quat[k], u)


def _slerp_rows(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
  """Row-wise slerp of unit quaternions q0, q1 [K, 4] at u [K, 1], the short way, normalized [K, 4]."""
  d = np.sum(q0 * q1, axis=1, keepdims=True)
  q1, d = np.where(d < 0, -q1, q1), np.abs(d)
  th = np.arccos(np.clip(d, -1.0, 1.0))
  s = np.sin(th)
  near = s < 1e-6  # (nearly) the same orientation: normalized lerp
  w0 = np.where(near, 1 - u, np.sin((1 - u) * th) / np.where(near, 1.0, s))
  w1 = np.where(near, u, np.sin(u * th) / np.where(near, 1.0, s))
  q = w0 * q0 + w1 * q1
  return q / np.linalg.norm(q, axis=1, keepdims=True)


class OdometryBuffer:
  """The last ``capacity`` odometry samples of the base, queried at any time."""

  def __init__(self, capacity: int = 256, max_hold_s: float = 0.05, max_gap_s: float = np.inf):
    self.capacity = int(capacity)
    self.max_hold_s = float(max_hold_s)
    self.max_gap_s = float(max_gap_s)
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

  def samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t [n], pos [n, 3], quat [n, 4]) of the kept samples, oldest first (read-only views)."""
    views = self._t[:self._n], self._pos[:self._n], self._quat[:self._n]
    for v in views:
      v.flags.writeable = False  # a view's flag only: the buffer still writes its own arrays
    return views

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
    """(pos [3], quat [4]) of the base at time t, or None (counted) when the history does not cover t: t before
    the oldest sample, more than max_hold_s after the newest, or between two samples more than max_gap_s apart."""
    n = self._n
    if n == 0 or not np.isfinite(t) or t < self._t[0] or t > self._t[n - 1] + self.max_hold_s:
      self.stats["no_pose"] += 1
      return None
    if t >= self._t[n - 1]:
      return self._pos[n - 1].copy(), self._quat[n - 1].copy()
    k = int(np.searchsorted(self._t[:n], t, side="right"))  # t in [t[k-1], t[k])
    if self._t[k] - self._t[k - 1] > self.max_gap_s:  # an odometry dropout around t
      self.stats["no_pose"] += 1
      return None
    pos, quat = poses_at(self._t[:n], self._pos[:n], self._quat[:n], np.array([t]))
    return pos[0], quat[0]

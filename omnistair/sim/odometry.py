"""DLIO-like odometry: ground-truth pose plus random-walk drift and white noise, 100 Hz.

Drift model (a LiDAR-inertial odometry: roll and pitch are gravity-observable, x, y, z, yaw are not):

* the drift state ``(e_x, e_y, e_z, e_yaw)`` is a random walk: over ``dt`` each component gets an
  increment ``N(0, rate * sqrt(dt))`` (``pos_rw`` m/sqrt(s) for x, y; ``z_rw`` for z; ``yaw_rw``
  rad/sqrt(s));
* heading drift also rotates the motion: the estimated position integrates the true displacement
  turned by ``e_yaw``: ``p_est[k] = p_est[k-1] + Rz(e_yaw) (p[k] - p[k-1]) + de_xyz``;
* outputs add white noise (``pos_noise`` m, ``yaw_noise`` / ``rp_noise`` rad), not accumulated;
* the estimated orientation is ``Rz(e_yaw + n_yaw) R(n_roll, n_pitch) R_true``.

``update`` with a time step ``dt <= 0`` (repeated or backward stamps) adds no drift. Deterministic
for a given generator seed and call sequence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omnistair.perception.frames import quat_to_mat


@dataclass(frozen=True)
class OdometryCfg:
  """Drift and noise of the simulated odometry."""

  rate_hz: float = 100.0  # output rate (DLIO in the paper: 100 Hz)
  pos_rw: float = 0.004  # m/sqrt(s), x and y random walk (~4 cm after 100 s)
  z_rw: float = 0.002  # m/sqrt(s), z random walk
  yaw_rw: float = 0.001  # rad/sqrt(s), heading random walk (~0.6 deg after 100 s)
  pos_noise: float = 0.002  # m, white noise on the output position
  yaw_noise: float = 0.001  # rad, white noise on the output heading
  rp_noise: float = 0.0005  # rad, white noise on roll and pitch

  @property
  def period(self) -> float:
    return 1.0 / self.rate_hz


def _rz(yaw: float) -> np.ndarray:
  c, s = math.cos(yaw), math.sin(yaw)
  return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(a: float) -> np.ndarray:
  c, s = math.cos(a), math.sin(a)
  return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a: float) -> np.ndarray:
  c, s = math.cos(a), math.sin(a)
  return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def mat_to_quat(m: np.ndarray) -> np.ndarray:
  """(w, x, y, z) unit quaternion (w >= 0) of a rotation matrix [3, 3]."""
  tr = m[0, 0] + m[1, 1] + m[2, 2]
  if tr > 0:
    s = math.sqrt(tr + 1.0) * 2
    q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
  elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
    s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
    q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
  elif m[1, 1] > m[2, 2]:
    s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
    q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
  else:
    s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
    q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
  q = np.asarray(q)
  q /= np.linalg.norm(q)
  return q if q[0] >= 0 else -q


class DriftingOdometry:
  """Ground truth -> DLIO-like estimate; call ``update`` at ``cfg.rate_hz`` with the true base pose."""

  def __init__(self, cfg: OdometryCfg = OdometryCfg(), rng: np.random.Generator | None = None):
    self.cfg = cfg
    self.rng = rng if rng is not None else np.random.default_rng(0)
    self.reset()

  def reset(self) -> None:
    """Forget the history: the next update starts a new trajectory with zero drift."""
    self.t: float | None = None
    self.drift_xyz = np.zeros(3)  # accumulated random-walk translation (m)
    self.drift_yaw = 0.0  # rad
    self._true_prev: np.ndarray | None = None
    self._est_base = np.zeros(3)  # noise-free estimated position
    self.est_pos = np.zeros(3)
    self.est_quat = np.array([1.0, 0.0, 0.0, 0.0])
    self._odom_T_world = np.eye(4)

  def update(self, t: float, true_pos: np.ndarray, true_quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Advance to time t (s) with the true base pose (pos [3], quat [4] wxyz) -> (est_pos [3], est_quat [4])."""
    cfg = self.cfg
    p = np.asarray(true_pos, dtype=np.float64).copy()
    r_true = quat_to_mat(np.asarray(true_quat, dtype=np.float64))
    if self.t is None:
      self._est_base = p.copy()
    else:
      dt = float(t) - self.t
      if dt > 0:
        sq = math.sqrt(dt)
        self.drift_yaw += self.rng.normal(0.0, cfg.yaw_rw * sq)
        step = self.rng.normal(0.0, 1.0, 3) * np.array([cfg.pos_rw, cfg.pos_rw, cfg.z_rw]) * sq
        self.drift_xyz += step
        self._est_base = self._est_base + _rz(self.drift_yaw) @ (p - self._true_prev) + step
      else:
        self._est_base = self._est_base + _rz(self.drift_yaw) @ (p - self._true_prev)
    if self.t is None or float(t) > self.t:
      self.t = float(t)
    self._true_prev = p
    n = self.rng.normal(0.0, 1.0, 6)
    est_pos = self._est_base + n[:3] * cfg.pos_noise
    r_est = _rz(self.drift_yaw + n[3] * cfg.yaw_noise) @ _rx(n[4] * cfg.rp_noise) @ _ry(n[5] * cfg.rp_noise) @ r_true
    self.est_pos = est_pos
    self.est_quat = mat_to_quat(r_est)
    # odom_T_world = T_est * T_true^-1: maps world-frame quantities into the odometry frame.
    t_ow = np.eye(4)
    t_ow[:3, :3] = r_est @ r_true.T
    t_ow[:3, 3] = est_pos - t_ow[:3, :3] @ p
    self._odom_T_world = t_ow
    return est_pos.copy(), self.est_quat.copy()

  def odom_T_world(self) -> np.ndarray:
    """Homogeneous transform [4, 4] taking world points into the odometry frame at the last update."""
    return self._odom_T_world.copy()

  def world_to_odom(self, pos: np.ndarray, mat: np.ndarray | None = None):
    """A world pose (pos [3], mat [3, 3]) or points [N, 3] expressed in the odometry frame."""
    t = self._odom_T_world
    pos = np.asarray(pos, dtype=np.float64)
    out = pos @ t[:3, :3].T + t[:3, 3]
    if mat is None:
      return out
    return out, t[:3, :3] @ np.asarray(mat, dtype=np.float64)

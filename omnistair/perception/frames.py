"""Pose math and the foot frame F (numpy only).

Conventions: quaternions are (w, x, y, z) as in MuJoCo; rotation matrices map body to world.

The foot frame F of a robot state is defined as:

* origin x, y: the base (pelvis) position projected on the ground plane of the odometry frame;
* origin z: the support-surface height, i.e. the z of the lowest foot sole in the odometry frame
  (``support_z``). When foot heights are not known it falls back to ``base_z - nominal_height``;
* axes: z up (gravity aligned), x along the base heading (yaw only, roll and pitch removed).

Local-map heights are ``z_point - support_z`` expressed in F; the 28 x 20 grid of
:mod:`omnistair.grid` is laid out in F's x-y plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

G1_NOMINAL_BASE_HEIGHT = 0.78
"""Pelvis height above the soles when the G1 stands in its default pose (m)."""


def quat_to_mat(q: np.ndarray) -> np.ndarray:
  """Rotation matrices from (w, x, y, z) quaternions; [..., 4] -> [..., 3, 3]."""
  q = np.asarray(q, dtype=np.float64)
  q = q / np.linalg.norm(q, axis=-1, keepdims=True)
  w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
  m = np.empty(q.shape[:-1] + (3, 3))
  m[..., 0, 0] = 1 - 2 * (y * y + z * z)
  m[..., 0, 1] = 2 * (x * y - w * z)
  m[..., 0, 2] = 2 * (x * z + w * y)
  m[..., 1, 0] = 2 * (x * y + w * z)
  m[..., 1, 1] = 1 - 2 * (x * x + z * z)
  m[..., 1, 2] = 2 * (y * z - w * x)
  m[..., 2, 0] = 2 * (x * z - w * y)
  m[..., 2, 1] = 2 * (y * z + w * x)
  m[..., 2, 2] = 1 - 2 * (x * x + y * y)
  return m


def rpy_to_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
  """(w, x, y, z) quaternion of the intrinsic z-y-x (yaw, pitch, roll) rotation, as in URDF rpy."""
  cr, sr = np.cos(roll / 2), np.sin(roll / 2)
  cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
  cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
  return np.array([
    cr * cp * cy + sr * sp * sy,
    sr * cp * cy - cr * sp * sy,
    cr * sp * cy + sr * cp * sy,
    cr * cp * sy - sr * sp * cy,
  ])


def yaw_from_quat(q: np.ndarray) -> np.ndarray:
  """Heading angle (rad) of (w, x, y, z) quaternions; [..., 4] -> [...]."""
  q = np.asarray(q, dtype=np.float64)
  w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
  return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def yaw_to_quat(yaw: float) -> np.ndarray:
  """(w, x, y, z) quaternion of a rotation about +z."""
  return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


@dataclass(frozen=True)
class FootFrame:
  """The foot frame F: origin (x, y, support z) and heading yaw in the odometry frame."""

  x: float
  y: float
  z: float
  yaw: float

  @staticmethod
  def from_base(
    base_pos: np.ndarray,
    base_quat: np.ndarray,
    support_z: float | None = None,
    nominal_height: float = G1_NOMINAL_BASE_HEIGHT,
  ) -> "FootFrame":
    """Foot frame of a base pose; ``support_z`` is the lowest sole height when known."""
    z = float(base_pos[2] - nominal_height) if support_z is None else float(support_z)
    return FootFrame(float(base_pos[0]), float(base_pos[1]), z, float(yaw_from_quat(base_quat)))

  def to_local(self, points: np.ndarray) -> np.ndarray:
    """Odometry-frame points [N, 3] expressed in F (x forward, y left, z above support)."""
    c, s = np.cos(self.yaw), np.sin(self.yaw)
    dx = points[:, 0] - self.x
    dy = points[:, 1] - self.y
    out = np.empty((points.shape[0], 3), dtype=np.float64)
    out[:, 0] = c * dx + s * dy
    out[:, 1] = -s * dx + c * dy
    out[:, 2] = points[:, 2] - self.z
    return out

  def to_world_xy(self, local_xy: np.ndarray) -> np.ndarray:
    """Points [..., 2] of F's x-y plane expressed in the odometry frame."""
    c, s = np.cos(self.yaw), np.sin(self.yaw)
    lx, ly = local_xy[..., 0], local_xy[..., 1]
    return np.stack([self.x + c * lx - s * ly, self.y + s * lx + c * ly], axis=-1)

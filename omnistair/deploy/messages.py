"""What flows in and out of the onboard controller: robot state, odometry, clouds, joint commands.

Arrays of joints are in the robot's own joint order (the names given to the controller once); the
policy's order is mapped by name inside (:class:`omnistair.deploy.policy.JointMap`). Quaternions are
(w, x, y, z); times are seconds on the controller's clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RobotState:
  """One low-level state reading."""

  t: float
  joint_pos: np.ndarray  # [J] rad, robot order
  joint_vel: np.ndarray  # [J] rad/s, robot order
  base_quat: np.ndarray  # [4] IMU orientation of the base (w, x, y, z), gravity-aligned world
  gyro: np.ndarray  # [3] rad/s, base angular velocity in the IMU (base) frame


@dataclass(frozen=True)
class OdometrySample:
  """One odometry pose of the base in the odometry frame."""

  t: float
  pos: np.ndarray  # [3]
  quat: np.ndarray  # [4] (w, x, y, z)


@dataclass(frozen=True)
class Cloud:
  """One LiDAR frame: points in the sensor frame and the sensor's pose in the base frame at its stamp."""

  t: float
  points: np.ndarray  # [N, 3] sensor frame
  sensor_pos_b: np.ndarray  # [3] sensor origin in the base frame
  sensor_mat_b: np.ndarray  # [3, 3] sensor-to-base rotation


@dataclass(frozen=True)
class JointCommand:
  """Per-joint PD command (robot order): tau = kp (q - q_j) + kd (dq - dq_j) + tau_ff on the motor side."""

  q: np.ndarray
  dq: np.ndarray
  kp: np.ndarray
  kd: np.ndarray
  tau_ff: np.ndarray

  @staticmethod
  def damping(n: int, kd: float) -> "JointCommand":
    """Zero stiffness, ``kd`` damping on every joint (the safe state)."""
    z = np.zeros(n)
    return JointCommand(z.copy(), z.copy(), z.copy(), np.full(n, float(kd)), z.copy())

"""The G1's motors: the joint each motor index drives, and the motor of each joint of a joint order
(numpy only). The controller on the wire (:mod:`omnistair.dds.onboard`) and the simulated G1 on DDS
(:mod:`omnistair.sim.dds_bridge`) map their joint arrays to ``LowCmd_`` / ``LowState_`` motors with it."""

from __future__ import annotations

import numpy as np

from omnistair.errors import UserError

G1_JOINTS = (
  "left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint", "left_knee_joint", "left_ankle_pitch_joint",
  "left_ankle_roll_joint", "right_hip_pitch_joint", "right_hip_roll_joint", "right_hip_yaw_joint", "right_knee_joint",
  "right_ankle_pitch_joint", "right_ankle_roll_joint", "waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint",
  "left_shoulder_pitch_joint", "left_shoulder_roll_joint", "left_shoulder_yaw_joint", "left_elbow_joint",
  "left_wrist_roll_joint", "left_wrist_pitch_joint", "left_wrist_yaw_joint", "right_shoulder_pitch_joint",
  "right_shoulder_roll_joint", "right_shoulder_yaw_joint", "right_elbow_joint", "right_wrist_roll_joint",
  "right_wrist_pitch_joint", "right_wrist_yaw_joint")
"""The 29-DOF G1's joints by motor index (motor_cmd[i] / motor_state[i]), named as in the G1 MJCF."""


def motor_map(joint_names: tuple[str, ...], source: str = "policy",
              in_motor_order: bool = False) -> tuple[tuple[str, ...], np.ndarray]:
  """(joints, the motor index of each [J] intp): the joints as given, or (``in_motor_order``) sorted by their
  motor; :class:`UserError` naming ``source`` when a joint is not a G1 motor."""
  unknown = [n for n in joint_names if n not in G1_JOINTS]
  if unknown:
    raise UserError(f"{source}: joints {unknown} are not G1 motors (known: {list(G1_JOINTS)})")
  names = tuple(n for n in G1_JOINTS if n in joint_names) if in_motor_order else tuple(joint_names)
  return names, np.array([G1_JOINTS.index(n) for n in names], np.intp)

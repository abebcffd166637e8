"""The motor of each joint, by name: as given or in motor order; a joint that is no G1 motor is named."""

import pytest

from omnistair.deploy.motors import G1_JOINTS, motor_map
from omnistair.errors import UserError


def test_motor_indices_as_given_and_in_motor_order():
  # knee joints: left is motor 3, right motor 9; waist yaw 12
  joints = ("waist_yaw_joint", "right_knee_joint", "left_knee_joint")
  names, idx = motor_map(joints)
  assert names == joints and idx.tolist() == [12, 9, 3]
  names, idx = motor_map(joints, in_motor_order=True)
  assert names == ("left_knee_joint", "right_knee_joint", "waist_yaw_joint") and idx.tolist() == [3, 9, 12]
  names, idx = motor_map(tuple(reversed(G1_JOINTS[:12])), in_motor_order=True)
  assert names == G1_JOINTS[:12] and idx.tolist() == list(range(12))


def test_unknown_joint_is_named_with_its_source():
  with pytest.raises(UserError, match=r"p.onnx: joints \['tail_joint'\] are not G1 motors"):
    motor_map(("left_hip_pitch_joint", "tail_joint"), "p.onnx")

"""Kinematic G1: state setting, gait helper, soles and sensor pose."""

from __future__ import annotations

import numpy as np
import pytest

from omnistair.perception.frames import yaw_to_quat
from omnistair.sim.robot import DEFAULT_JOINT_POS, KinematicG1, gait_base_height, gait_joint_pos
from omnistair.sim.scene import build_scene
from omnistair.terrain.spec import TerrainSpec


@pytest.fixture(scope="module")
def robot() -> KinematicG1:
  return KinematicG1(build_scene(TerrainSpec()))


def test_set_state_base_and_joints(robot):
  robot.set_state(np.array([1.0, 2.0, 0.8]), yaw_to_quat(0.7), {"left_knee_joint": 0.5})
  pos, quat = robot.base_pose()
  np.testing.assert_allclose(pos, (1.0, 2.0, 0.8))
  np.testing.assert_allclose(quat, yaw_to_quat(0.7))
  adr = robot.model.joint("left_knee_joint").qposadr[0]
  assert robot.data.qpos[adr] == 0.5
  assert robot.data.qpos[robot.model.joint("right_knee_joint").qposadr[0]] == DEFAULT_JOINT_POS["right_knee_joint"]
  np.testing.assert_allclose(robot.data.xpos[robot.model.body("pelvis").id], (1.0, 2.0, 0.8))
  with pytest.raises(KeyError):
    robot.set_state(np.zeros(3), np.array([1.0, 0, 0, 0]), {"no_joint": 0.0})


def test_default_stance_on_ground(robot):
  robot.set_state(np.zeros(3), np.array([1.0, 0, 0, 0]))
  robot.place_on_ground(0.2)
  soles = robot.sole_positions()
  np.testing.assert_allclose(soles[:, 2], 0.2, atol=1e-6)
  assert soles[0, 1] > 0.05 and soles[1, 1] < -0.05  # left is +y


def test_gait_soles_swing_and_stance(robot):
  h = gait_base_height()
  lows, lifts, xs = [], [], []
  for phase in np.linspace(0, 1, 17):
    robot.set_state(np.array([0.0, 0.0, h]), np.array([1.0, 0, 0, 0]), gait_joint_pos(phase, stride=0.3, lift=0.1))
    soles = robot.sole_positions()
    lows.append(soles[:, 2].min())
    lifts.append(soles[:, 2].max())
    xs.append(soles[:, 0])
  np.testing.assert_allclose(lows, 0.0, atol=2e-3)  # the stance sole is on the ground
  assert max(lifts) == pytest.approx(0.1, abs=5e-3)  # swing clearance at mid-swing
  xs = np.asarray(xs)
  assert np.ptp(xs[:, 0]) == pytest.approx(0.3, abs=0.01)  # foot travel = stride
  # left and right alternate: at phase 0.25 the left foot is up, at 0.75 the right one
  robot.set_state(np.array([0.0, 0.0, h]), np.array([1.0, 0, 0, 0]), gait_joint_pos(0.25, 0.3, 0.1))
  s = robot.sole_positions()
  assert s[0, 2] > 0.09 and s[1, 2] < 1e-3
  robot.set_state(np.array([0.0, 0.0, h]), np.array([1.0, 0, 0, 0]), gait_joint_pos(0.75, 0.3, 0.1))
  s = robot.sole_positions()
  assert s[1, 2] > 0.09 and s[0, 2] < 1e-3


def test_gait_feet_flat_and_lateral(robot):
  h = gait_base_height()
  robot.set_state(np.array([0.0, 0.0, h]), np.array([1.0, 0, 0, 0]), gait_joint_pos(0.4, 0.3, 0.08, lateral=0.1))
  for name in ("left_ankle_roll_link", "right_ankle_roll_link"):
    z_axis = robot.data.xmat[robot.model.body(name).id].reshape(3, 3)[:, 2]
    assert z_axis[2] > 0.999
  ys = []
  for phase in np.linspace(0, 1, 9):
    robot.set_state(np.array([0.0, 0.0, h]), np.array([1.0, 0, 0, 0]), gait_joint_pos(phase, 0.0, 0.05, lateral=0.1))
    ys.append(robot.sole_positions()[0, 1])
  assert np.ptp(ys) == pytest.approx(0.1, abs=0.02)


def test_sensor_pose_on_head(robot):
  robot.set_state(np.array([0.5, -0.5, gait_base_height()]), yaw_to_quat(1.0))
  pos, mat = robot.sensor_pose()
  assert pos[2] == pytest.approx(gait_base_height() + 0.47, abs=0.03)  # head, ~1.2 m above ground
  np.testing.assert_allclose(pos[:2], (0.5, -0.5), atol=0.02)
  assert mat[2, 2] < -0.99  # mounted upside-down
  np.testing.assert_allclose(mat @ mat.T, np.eye(3), atol=1e-9)

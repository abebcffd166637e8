"""Sole kinematics against MuJoCo's, odometry interpolation at a stamp, scripted commands."""

import math

import mujoco
import numpy as np
import pytest

from g1_policy import g1_joint_names, g1_model, g1_values
from omnistair.deploy.commands import CommandSegment, LatestCommand, ScriptedCommand
from omnistair.deploy.kinematics import SiteKinematics
from omnistair.deploy.odometry import OdometryBuffer, poses_at
from omnistair.perception.frames import rpy_to_quat


def test_sole_positions_match_mujoco():
  m = g1_model()
  d = mujoco.MjData(m)
  names = g1_joint_names()
  kin = SiteKinematics(g1_values()["deploy.kinematics"], tuple(names))
  rng = np.random.default_rng(1)
  for _ in range(5):
    q = rng.uniform(-0.5, 0.5, len(names))
    quat = rpy_to_quat(*rng.uniform(-0.3, 0.3, 3))
    pos = rng.uniform(-1, 1, 3)
    d.qpos[:3], d.qpos[3:7] = pos, quat
    for n, v in zip(names, q):
      d.qpos[m.joint(n).qposadr[0]] = v
    mujoco.mj_kinematics(m, d)
    soles = d.site_xpos[[m.site("left_foot").id, m.site("right_foot").id]]
    r = d.xmat[m.body("pelvis").id].reshape(3, 3)
    np.testing.assert_allclose(kin.site_positions(q) @ r.T + pos, soles, atol=1e-12)
    assert kin.lowest_site_z(pos, quat, q) == pytest.approx(soles[:, 2].min(), abs=1e-12)


def test_odometry_interpolates_to_the_stamp():
  b = OdometryBuffer(capacity=4, max_hold_s=0.05)
  q0, q1 = rpy_to_quat(0, 0, 0.0), rpy_to_quat(0, 0, 0.2)
  assert b.add(1.00, [0.0, 0.0, 0.8], q0) and b.add(1.01, [0.1, -0.2, 0.8], q1)
  pos, quat = b.pose_at(1.0025)  # a quarter of the way
  np.testing.assert_allclose(pos, [0.025, -0.05, 0.8])
  np.testing.assert_allclose(quat, rpy_to_quat(0, 0, 0.05), atol=1e-12)
  np.testing.assert_allclose(b.pose_at(1.05)[0], [0.1, -0.2, 0.8])  # newest pose held up to 50 ms
  assert b.pose_at(1.07) is None and b.pose_at(0.99) is None
  assert b.stats["no_pose"] == 2


def test_odometry_drops_bad_samples_and_keeps_capacity():
  b = OdometryBuffer(capacity=3)
  q = np.array([1.0, 0, 0, 0])
  assert not b.add(1.0, [np.nan, 0, 0], q)
  assert not b.add(1.0, [0, 0, 0], [0, 0, 0, 0])
  for k in range(5):
    assert b.add(1.0 + 0.01 * k, [k, 0, 0], q)
  assert not b.add(1.02, [9, 9, 9], q)  # not newer than the last
  assert b.stats == {"samples": 5, "dropped_nonfinite": 2, "dropped_out_of_order": 1, "no_pose": 0}
  assert b.pose_at(1.015) is None  # only the last three samples (1.02 .. 1.04) are kept
  np.testing.assert_allclose(b.pose_at(1.025)[0], [2.5, 0, 0])


def test_slerp_takes_the_short_way():
  q0 = rpy_to_quat(0, 0, 0.1)
  q1 = -rpy_to_quat(0, 0, 0.3)  # the same rotation as +q1
  _, quat = poses_at(np.array([0.0, 1.0]), np.zeros((2, 3)), np.stack([q0, q1]), np.array([0.5]))
  np.testing.assert_allclose(quat[0], rpy_to_quat(0, 0, 0.2), atol=1e-12)


def test_scripted_command_plays_segments_and_clamps():
  c = ScriptedCommand((CommandSegment(1.0, 0.5), CommandSegment(2.0, 0.0, 0.9, 0.2)), start=0.5,
                      ranges={"lin_vel_y": [-0.6, 0.6]})
  np.testing.assert_array_equal(c(0.2), [0, 0, 0])
  np.testing.assert_array_equal(c(1.0), [0.5, 0, 0])
  np.testing.assert_array_equal(c(2.0), [0, 0.6, 0.2])  # vy clamped to the trained range
  np.testing.assert_array_equal(c(3.6), [0, 0, 0])
  assert c.end == 3.5
  bad = ScriptedCommand((CommandSegment(1.0, math.nan),))
  np.testing.assert_array_equal(bad(0.5), [0, 0, 0])
  assert bad.nonfinite == 1


def test_latest_command_times_out():
  c = LatestCommand(timeout_s=0.5)
  c.set(1.0, 0.3, 0.0, 0.1)
  c.set(1.1, math.inf, 0.0, 0.0)  # ignored, counted
  np.testing.assert_array_equal(c(1.4), [0.3, 0, 0.1])
  np.testing.assert_array_equal(c(1.6), [0, 0, 0])
  assert c.nonfinite == 1

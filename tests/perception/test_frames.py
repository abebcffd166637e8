"""The foot frame F: origin under the base on the support surface, x along the base heading."""

import math

import numpy as np

from omnistair.perception.frames import FootFrame, quat_to_mat, rpy_to_quat, yaw_from_quat, yaw_to_quat


def test_from_base_drops_roll_and_pitch_and_uses_support_height():
  q = rpy_to_quat(0.2, -0.1, 0.7)
  f = FootFrame.from_base(np.array([1.0, 2.0, 1.5]), q, support_z=0.45)
  assert (f.x, f.y, f.z) == (1.0, 2.0, 0.45) and math.isclose(f.yaw, 0.7)
  assert math.isclose(FootFrame.from_base(np.array([0, 0, 1.0]), q).z, 1.0 - 0.78)


def test_to_local_by_hand_and_round_trip():
  f = FootFrame(1.0, 2.0, 0.3, math.pi / 2)
  # a point 0.5 m ahead of a robot facing +y lies at world (1.0, 2.5)
  np.testing.assert_allclose(f.to_local(np.array([[1.0, 2.5, 0.45]])), [[0.5, 0.0, 0.15]], atol=1e-12)
  np.testing.assert_allclose(f.to_local(np.array([[0.8, 2.0, 0.3]])), [[0.0, 0.2, 0.0]], atol=1e-12)  # left
  xy = np.random.default_rng(0).normal(size=(50, 2))
  back = f.to_local(np.column_stack([f.to_world_xy(xy), np.zeros(50)]))[:, :2]
  np.testing.assert_allclose(back, xy, atol=1e-12)


def test_quaternion_helpers_agree():
  q = rpy_to_quat(0.0, 0.0, -2.0)
  assert np.allclose(q, yaw_to_quat(-2.0)) and math.isclose(yaw_from_quat(q), -2.0)
  r = quat_to_mat(rpy_to_quat(math.pi, 0.0, 0.0))
  np.testing.assert_allclose(r, np.diag([1.0, -1.0, -1.0]), atol=1e-12)  # upside-down about x

"""Replay places a cloud with the base pose interpolated at its stamp (the onboard OdometryBuffer's rule), and drops
(counts) a cloud outside the odometry's span or across an odometry dropout."""

import types

import numpy as np

from omnistair.io.ros2 import BagEvent
from omnistair.replay import ReplayCfg, replay

Q0 = np.array([1.0, 0.0, 0.0, 0.0])  # yaw 0
Q90 = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])  # yaw 90 degrees about z


class RecordingMap:
  """Stands in for the rolling map: keeps what replay fuses."""

  def __init__(self):
    self.fused, self.stats = [], {}

  def warmup(self):
    pass

  def fuse(self, pts, sensor_pos, base_pos, t):
    self.fused.append((t, np.array(pts, np.float64), np.array(sensor_pos), np.array(base_pos)))

  def extract(self, frame, t, pos):
    return types.SimpleNamespace(height=np.zeros((2, 2)), invalid=np.ones((2, 2), bool), info={})


def _odom(t, pos, quat=Q0):
  return BagEvent("odom", t, pos=np.array(pos, np.float64), quat=quat)


def _cloud(t, pts=((1.0, 0.0, 0.0),)):
  return BagEvent("cloud", t, points=np.array(pts, np.float32), frame_id="mid360")


def _run(events, cfg=ReplayCfg()):
  m = RecordingMap()
  run = replay(events, cfg, extrinsic=(np.zeros(3), np.eye(3)), rolling_map=m)  # sensor at the base origin
  list(run)
  return m, run.stats


def test_a_cloud_halfway_between_two_poses_is_placed_at_the_interpolated_pose():
  # poses at 0.00 s: (0, 0, 0.78), yaw 0 and at 0.10 s: (0.2, 0.4, 0.78), yaw 90; clouds at 0.05 and 0.025 s
  ev = [_odom(0.0, [0, 0, 0.78]), _cloud(0.05), _cloud(0.025), _odom(0.1, [0.2, 0.4, 0.78], Q90)]
  m, stats = _run(ev)
  assert stats.fused == 2 and stats.clouds_without_pose == 0
  t, pts, s_pos, base = m.fused[0]
  assert t == 0.05
  np.testing.assert_allclose(base, [0.1, 0.2, 0.78], atol=1e-12)  # halfway in position
  np.testing.assert_allclose(s_pos, [0.1, 0.2, 0.78], atol=1e-12)
  # halfway in orientation: yaw 45, so sensor x (1, 0, 0) points along (cos 45, sin 45, 0)
  np.testing.assert_allclose(pts, [[0.1 + 0.5 ** 0.5, 0.2 + 0.5 ** 0.5, 0.78]], atol=1e-6)
  _, pts, _, base = m.fused[1]  # a quarter: (0.05, 0.1, 0.78) and yaw 22.5 (slerp, not lerp of the quaternion)
  np.testing.assert_allclose(base, [0.05, 0.1, 0.78], atol=1e-12)
  np.testing.assert_allclose(pts, [[0.05 + np.cos(np.pi / 8), 0.1 + np.sin(np.pi / 8), 0.78]], atol=1e-6)


def test_a_cloud_on_an_odometry_stamp_takes_that_pose():
  ev = [_odom(0.0, [0, 0, 0.78]), _odom(0.02, [1.0, 0, 0.78], Q90), _cloud(0.02), _odom(0.04, [2.0, 0, 0.78])]
  m, stats = _run(ev)
  assert stats.fused == 1
  _, pts, _, base = m.fused[0]
  np.testing.assert_allclose(base, [1.0, 0, 0.78], atol=1e-12)
  np.testing.assert_allclose(pts, [[1.0, 1.0, 0.78]], atol=1e-6)  # yaw 90: sensor x along odometry y


def test_clouds_outside_the_odometry_span_or_across_a_dropout_are_dropped_and_counted():
  ev = [_cloud(-0.01),  # before the first pose: no pose (the onboard rule, no extrapolation backwards)
        _odom(0.0, [0, 0, 0.78]), _odom(0.02, [0.02, 0, 0.78]),
        _cloud(0.3),  # in a 0.48 s dropout (more than max_odometry_gap 0.2 s)
        _odom(0.5, [0.5, 0, 0.78]), _odom(0.52, [0.52, 0, 0.78]), _odom(0.7, [0.7, 0, 0.78]),
        _cloud(0.6),  # between samples 0.18 s apart: interpolated
        _cloud(0.74),  # 0.04 s after the newest sample: its pose held (max_pose_hold 0.05 s)
        _cloud(0.8)]  # 0.1 s after it: no pose
  m, stats = _run(ev)
  assert stats.clouds == 5 and stats.fused == 2 and stats.clouds_without_pose == 3
  assert [f[0] for f in m.fused] == [0.6, 0.74]
  np.testing.assert_allclose(m.fused[0][3], [0.6, 0, 0.78], atol=1e-12)
  np.testing.assert_allclose(m.fused[1][3], [0.7, 0, 0.78], atol=1e-12)
  m, stats = _run(ev, ReplayCfg(max_odometry_gap=0.5, max_pose_hold=0.2))  # both limits are settings
  assert stats.fused == 4 and stats.clouds_without_pose == 1
  np.testing.assert_allclose(m.fused[0][3], [0.3, 0, 0.78], atol=1e-12)  # 0.02 + (0.28 / 0.48) * 0.48


def test_odometry_stamped_out_of_order_is_dropped_and_counted():
  ev = [_odom(0.0, [0, 0, 0.78]), _odom(0.1, [1.0, 0, 0.78]), _odom(0.05, [9.0, 0, 0.78]), _odom(0.1, [9.0, 0, 0.78]),
        _cloud(0.05), _odom(0.2, [2.0, 0, 0.78])]
  m, stats = _run(ev)
  assert stats.odometry == 5 and stats.odometry_out_of_order == 2 and stats.bad_poses == 0
  np.testing.assert_allclose(m.fused[0][3], [0.5, 0, 0.78], atol=1e-12)  # between the two kept samples

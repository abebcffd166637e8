"""ROS 2 messages and bags: PointCloud2 decoding, and a simulated run replayed bit-for-bit."""

import numpy as np
import pytest

from omnistair.io.messages import pointcloud2_to_xyz
from omnistair.io.ros2 import BagWriter, decode_pose, pose_to_odometry, read_bag, typestore, xyz_to_pointcloud2


def test_pointcloud2_round_trip_and_livox_like_layout():
  pts = np.random.default_rng(0).normal(size=(100, 3)).astype(np.float32)
  np.testing.assert_array_equal(pointcloud2_to_xyz(xyz_to_pointcloud2(pts, 1.5, "mid360")), pts)
  # a Livox-style layout: x y z intensity(f32) tag(u8) line(u8) timestamp(f64), point_step 26
  ts = typestore().types
  f = ts["sensor_msgs/msg/PointField"]
  fields = [f(name="x", offset=0, datatype=7, count=1), f(name="y", offset=4, datatype=7, count=1),
            f(name="z", offset=8, datatype=7, count=1), f(name="intensity", offset=12, datatype=7, count=1),
            f(name="tag", offset=16, datatype=2, count=1), f(name="line", offset=17, datatype=2, count=1),
            f(name="timestamp", offset=18, datatype=8, count=1)]
  dt = np.dtype({"names": ["x", "y", "z", "i", "tag", "line", "ts"], "formats": ["<f4"] * 4 + ["u1", "u1", "<f8"],
                 "offsets": [0, 4, 8, 12, 16, 17, 18], "itemsize": 26})
  buf = np.zeros(100, dt)
  buf["x"], buf["y"], buf["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
  header = ts["std_msgs/msg/Header"](stamp=ts["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="livox")
  msg = ts["sensor_msgs/msg/PointCloud2"](header=header, height=1, width=100, fields=fields, is_bigendian=False,
                                          point_step=26, row_step=2600, data=buf.view(np.uint8).reshape(-1),
                                          is_dense=True)
  np.testing.assert_array_equal(pointcloud2_to_xyz(msg), pts)
  bad = ts["sensor_msgs/msg/PointCloud2"](header=msg.header, height=1, width=100, fields=fields[3:], is_bigendian=False,
                                          point_step=26, row_step=2600, data=msg.data, is_dense=True)
  with pytest.raises(ValueError, match="no field"):
    pointcloud2_to_xyz(bad)
  short = ts["sensor_msgs/msg/PointCloud2"](header=msg.header, height=1, width=200, fields=fields, is_bigendian=False,
                                            point_step=26, row_step=5200, data=msg.data, is_dense=True)
  with pytest.raises(ValueError, match="buffer"):
    pointcloud2_to_xyz(short)


def test_odometry_round_trip():
  msg = pose_to_odometry(2.25, np.array([1.0, 2.0, 0.8]), np.array([0.9, 0.1, 0.2, 0.3]))
  ev = decode_pose(typestore().serialize_cdr(msg, "nav_msgs/msg/Odometry"), "nav_msgs/msg/Odometry")
  assert ev.kind == "odom" and ev.t == 2.25 and ev.frame_id == "odom"
  assert np.allclose(ev.pos, [1, 2, 0.8]) and np.allclose(ev.quat, [0.9, 0.1, 0.2, 0.3])


def test_a_stamp_a_hair_below_a_whole_second_carries_into_sec():
  msg = pose_to_odometry(1.9999999999, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
  assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (2, 0)  # not (1, 0): the carry is kept
  cloud = xyz_to_pointcloud2(np.zeros((1, 3), np.float32), 2.9999999996, "mid360")
  assert (cloud.header.stamp.sec, cloud.header.stamp.nanosec) == (3, 0)


def test_bag_errors_are_clear(tmp_path):
  with pytest.raises(FileNotFoundError):
    list(read_bag(tmp_path / "nope", "/a", "/b"))
  with BagWriter(tmp_path / "bag", {"/odom": "nav_msgs/msg/Odometry"}) as w:
    w.write("/odom", pose_to_odometry(0.1, np.zeros(3), np.array([1.0, 0, 0, 0])), 0.1)
  with pytest.raises(ValueError, match="no topic '/livox/lidar'"):
    list(read_bag(tmp_path / "bag", "/livox/lidar", "/odom"))

"""The numpy codecs against cyclonedds' own (de)serializer and Unitree's C struct layouts."""

import struct
from dataclasses import dataclass

import cyclonedds.idl as idl
import cyclonedds.idl.annotations as annotate
import cyclonedds.idl.types as types
import numpy as np
import pytest

from omnistair.dds import ros2_msgs as rm
from omnistair.dds.layout import Layout
from omnistair.dds.remote import RemoteKeys, decode_remote, encode_remote
from omnistair.dds.unitree_hg import (LOWCMD, LOWSTATE, IMUState_, LowCmd_, LowState_, MotorCmd_, MotorState_,
                                      decode_lowcmd, decode_lowstate, encode_lowcmd, encode_lowstate)
from test_dds_crc import unitree_word_crc

LOWCMD_FMT = "<2B2x" + "B3x5fI" * 35 + "5I"  # Unitree's C struct of LowCmd_ (1004 bytes)
LOWSTATE_FMT = "<2I2B2xI" + "13fh2x" + "B3x4f2hf7I" * 35 + "40B5I"  # ... of LowState_ (2092 bytes)


def padded(b: bytes) -> bytes:
  return b + b"\x00" * (-len(b) % 4)  # DataWriter.write pads samples to 4 bytes


def f32(x):
  return float(np.float32(x))


def a_lowcmd() -> LowCmd_:
  return LowCmd_(mode_pr=0, mode_machine=5, reserve=[1, 2, 3, 4], crc=0,
                 motor_cmd=[MotorCmd_(i % 2, f32(0.1 * i), f32(-0.2 * i), f32(0.3 * i), f32(40 + i),
                                      f32(1 + 0.1 * i), i) for i in range(35)])


def test_struct_sizes_are_unitrees():
  assert struct.calcsize(LOWCMD_FMT) == LOWCMD.c.size == 1004
  assert struct.calcsize(LOWSTATE_FMT) == LOWSTATE.c.size == 2092
  assert LOWCMD.cdr.size == 1000 and LOWSTATE.cdr.size == 2088  # XCDR1 bodies: no struct padding


def test_layout_rules_by_hand():
  @dataclass
  @annotate.final
  class In_(idl.IdlStruct, typename="t.In_"):
    a: types.uint8
    b: types.float64

  @dataclass
  @annotate.final
  class Out_(idl.IdlStruct, typename="t.Out_"):
    x: types.uint8
    inner: types.array[In_, 2]
    y: types.int16

  cdr, c = Layout(Out_, "cdr"), Layout(Out_, "c")
  # CDR: x@0, inner[0].a@1, b@8, inner[1].a@16, b@24, y@32 -> 34 bytes
  assert cdr.leaves["inner.a"].offsets.tolist() == [1, 16] and cdr.leaves["inner.b"].offsets.tolist() == [8, 24]
  assert cdr.leaves["y"].offsets.tolist() == 32 and cdr.size == 34
  # C: x@0, inner aligned to 8: [0]@8 (a@8, b@16), [1]@24 (a@24, b@32), y@40, size 48 (aligned to 8)
  assert c.leaves["inner.a"].offsets.tolist() == [8, 24] and c.leaves["inner.b"].offsets.tolist() == [16, 32]
  assert c.leaves["y"].offsets.tolist() == 40 and c.size == 48
  m = Out_(3, [In_(1, 0.5), In_(2, -1.5)], -7)
  body = np.frombuffer(m.serialize(), np.uint8)[4:]
  assert cdr.get(body, "inner.b").tolist() == [0.5, -1.5] and int(cdr.get(body, "y")) == -7


def test_lowcmd_equals_cyclonedds_and_unitrees_struct():
  m = a_lowcmd()
  ser = m.serialize()
  img = LOWCMD.c_image(ser)
  vals = [0, 5]
  for c in m.motor_cmd:
    vals += [c.mode, c.q, c.dq, c.tau, c.kp, c.kd, c.reserve]
  assert img.tobytes() == struct.pack(LOWCMD_FMT, *vals, 1, 2, 3, 4, 0)
  assert LOWCMD.serialize_c(img) == padded(ser)


def test_encode_lowcmd_sets_unitrees_crc_and_decodes_in_cyclonedds():
  q = np.linspace(-1, 1, 29)
  raw = encode_lowcmd(q, np.zeros(29), np.full(29, 40.0), np.full(29, 2.0), np.full(29, 0.5), mode_machine=7)
  m = LowCmd_.deserialize(raw)  # cyclonedds reads it
  assert m.mode_machine == 7 and m.mode_pr == 0
  assert [c.mode for c in m.motor_cmd] == [1] * 29 + [0] * 6
  np.testing.assert_allclose([c.q for c in m.motor_cmd[:29]], q.astype(np.float32))
  assert m.motor_cmd[30].kp == 0.0
  vals = [m.mode_pr, m.mode_machine]
  for c in m.motor_cmd:
    vals += [c.mode, c.q, c.dq, c.tau, c.kp, c.kd, c.reserve]
  words = struct.unpack("<251I", struct.pack(LOWCMD_FMT, *vals, *m.reserve, m.crc))
  assert m.crc == unitree_word_crc(words[:250])  # the CRC over the C struct without its last word
  f = decode_lowcmd(raw)
  assert f.crc_ok and f.crc == m.crc and f.mode_machine == 7
  np.testing.assert_array_equal(f.kd[:29], np.float32(2.0))


def test_a_flipped_byte_fails_the_crc():
  raw = bytearray(encode_lowcmd(np.ones(29), np.zeros(29), np.ones(29), np.ones(29), np.zeros(29), 5))
  raw[4 + 8] ^= 0x01  # a bit of motor 0's q
  assert not decode_lowcmd(bytes(raw)).crc_ok
  raw = bytearray(encode_lowstate(1, 5, [1, 0, 0, 0], [0, 0, 0], [0, 0, 9.8], [0, 0, 0], np.zeros(29), np.zeros(29)))
  raw[-8] ^= 0x80  # the crc itself (body ends with reserve[4], crc, padding)
  assert not decode_lowstate(bytes(raw)).crc_ok


def test_lowstate_equals_cyclonedds_and_unitrees_struct():
  m = LowState_(version=[1, 2], mode_pr=0, mode_machine=5, tick=123456,
                imu_state=IMUState_([1.0, 0.0, 0.0, 0.0], [0.25, -0.5, 1.0], [0.0, 0.0, 9.75], [0.0, 0.125, 0.0], 31),
                motor_state=[MotorState_(1, f32(0.01 * i), f32(0.1 * i), 0.0, f32(-i), [30 + i, 40], f32(24.5),
                                         [i, 2 * i], 0, [0, 0, 0, i]) for i in range(35)],
                wireless_remote=list(range(40)), reserve=[0, 0, 0, 9], crc=0)
  ser = m.serialize()
  img = LOWSTATE.c_image(ser)
  vals = [*m.version, m.mode_pr, m.mode_machine, m.tick, *m.imu_state.quaternion, *m.imu_state.gyroscope,
          *m.imu_state.accelerometer, *m.imu_state.rpy, m.imu_state.temperature]
  for s in m.motor_state:
    vals += [s.mode, s.q, s.dq, s.ddq, s.tau_est, *s.temperature, s.vol, *s.sensor, s.motorstate, *s.reserve]
  vals += [*m.wireless_remote, *m.reserve, m.crc]
  assert img.tobytes() == struct.pack(LOWSTATE_FMT, *vals)
  assert LOWSTATE.serialize_c(img) == padded(ser)
  f = decode_lowstate(ser)
  assert f.tick == 123456 and f.mode_machine == 5 and f.wireless_remote == bytes(range(40))
  np.testing.assert_array_equal(f.gyroscope, [0.25, -0.5, 1.0])
  assert not f.crc_ok  # crc 0 is not the CRC of this state


def test_encode_lowstate_round_trip():
  q = np.arange(29) * 0.01
  raw = encode_lowstate(99, 5, [0.5, 0.5, 0.5, 0.5], [0.1, 0.2, 0.3], [0, 0, 9.8], [0, 0, 0], q, -q,
                        tau_est=q * 10, wireless_remote=encode_remote(("A",), ly=0.5))
  m = LowState_.deserialize(raw)
  assert m.tick == 99 and m.motor_state[28].q == pytest.approx(0.28) and m.motor_state[29].mode == 0
  f = decode_lowstate(raw)
  assert f.crc_ok and f.crc == m.crc
  np.testing.assert_allclose(f.dq[:29], -q, rtol=1e-6)
  r = decode_remote(f.wireless_remote)
  assert r.pressed("A") and not r.pressed("B") and r.ly == 0.5


def test_short_or_foreign_samples_are_value_errors():
  with pytest.raises(ValueError):
    decode_lowcmd(b"\x00\x01\x00\x00" + b"\x00" * 100)
  with pytest.raises(ValueError, match="little-endian CDR"):
    decode_lowstate(b"\x00\x00\x00\x00" + b"\x00" * 2088)  # big-endian encapsulation


def test_odometry_codec():
  raw = rm.encode_odometry(12.25, [1.0, 2.0, 3.0], [0.5, 0.5, 0.5, 0.5], "odom", "pelvis", lin_vel=(0.3, 0, 0))
  m = rm.Odometry_.deserialize(raw)
  assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id, m.child_frame_id) == (12, 250000000, "odom",
                                                                                               "pelvis")
  assert (m.pose.pose.orientation.w, m.pose.pose.position.z, m.twist.twist.linear.x) == (0.5, 3.0, 0.3)
  built = rm.Odometry_(rm.Header_(rm.Time_(12, 250000000), "odom"), "pelvis",
                       rm.PoseWithCovariance_(rm.Pose_(rm.Point_(1, 2, 3), rm.Quaternion_(0.5, 0.5, 0.5, 0.5))),
                       rm.TwistWithCovariance_(rm.Twist_(rm.Vector3_(0.3, 0, 0))))
  assert padded(built.serialize()) == raw
  o = rm.decode_odometry(built.serialize())
  assert o.t == 12.25 and o.quat.tolist() == [0.5, 0.5, 0.5, 0.5] and o.pos.tolist() == [1, 2, 3]
  with pytest.raises(ValueError):
    rm.decode_odometry(raw[:40])


def livox_style_cloud(pts: np.ndarray, t_sec: int = 5) -> rm.PointCloud2_:
  """A PointCloud2 in livox_ros_driver2's xfer_format 0 layout: x y z intensity (float32), tag line (uint8),
  timestamp (float64): 26-byte points."""
  dt = np.dtype({"names": ["x", "y", "z", "i", "tag", "line", "ts"], "formats": ["<f4"] * 4 + ["u1", "u1", "<f8"],
                 "offsets": [0, 4, 8, 12, 16, 17, 18], "itemsize": 26})
  rec = np.zeros(len(pts), dt)
  rec["x"], rec["y"], rec["z"] = pts.T
  rec["i"] = 7
  fields = [rm.PointField_(n, o, d, 1) for n, o, d in
            (("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 12, 7), ("tag", 16, 2), ("line", 17, 2),
             ("timestamp", 18, 8))]
  return rm.PointCloud2_(rm.Header_(rm.Time_(t_sec, 0), "livox_frame"), 1, len(pts), fields, False, 26, 26 * len(pts),
                         rec.tobytes(), True)


def test_pointcloud2_codec():
  pts = np.random.default_rng(0).normal(size=(500, 3)).astype(np.float32)
  raw = rm.encode_pointcloud2(3.5, pts, "mid360")
  m = rm.PointCloud2_.deserialize(raw)
  assert (m.width, m.point_step, [f.name for f in m.fields], m.header.frame_id) == (500, 12, ["x", "y", "z"], "mid360")
  np.testing.assert_array_equal(np.frombuffer(bytes(m.data), "<f4").reshape(-1, 3), pts)
  c = rm.decode_pointcloud2(raw)
  assert c.t == 3.5 and c.frame_id == "mid360"
  np.testing.assert_array_equal(c.points, pts)
  c = rm.decode_pointcloud2(livox_style_cloud(pts).serialize())  # any layout with float x, y, z
  assert c.frame_id == "livox_frame" and c.t == 5.0
  np.testing.assert_array_equal(c.points, pts)


def test_oversize_cloud_is_refused_before_its_points():
  pts = np.zeros((1000, 3), np.float32)
  raw = rm.encode_pointcloud2(1.0, pts)
  with pytest.raises(rm.CloudTooLarge, match="1000 points"):
    rm.decode_pointcloud2(raw, max_points=999)
  head = raw[:80]  # the header and fields only: still refused by its count
  with pytest.raises(rm.CloudTooLarge):
    rm.decode_pointcloud2(head, max_points=999)
  with pytest.raises(ValueError):
    rm.decode_pointcloud2(head)  # the data is missing


def test_custommsg_codec():
  from omnistair.io import livox

  pts = np.random.default_rng(1).normal(size=(50, 3)).astype(np.float32)
  raw = livox.encode_cdr(2.0, "livox_frame", pts, offset_time=np.arange(50) * 1000)
  m = rm.CustomMsg_.deserialize(raw)  # our IDL type reads the driver's layout
  assert m.point_num == 50 and m.points[3].offset_time == 3000 and m.points[3].x == pts[3, 0]
  assert rm.livox_point_count(raw) == 50
  c = rm.decode_custommsg(raw)
  np.testing.assert_array_equal(c.points, pts)
  assert c.point_dt[3] == pytest.approx(3e-6)
  with pytest.raises(rm.CloudTooLarge):
    rm.decode_custommsg(raw, max_points=49)


def test_ros_topic_names():
  assert rm.ros_topic("/livox/lidar") == "rt/livox/lidar" and rm.ros_topic("rt/x") == "rt/x"
  assert rm.ros_topic("dlio/odom_node/odom") == "rt/dlio/odom_node/odom"


def test_remote_keys_edges():
  k = RemoteKeys()
  assert k.update(decode_remote(encode_remote(("start",)))) == {"start"}
  assert k.update(decode_remote(encode_remote(("start", "A")))) == {"A"}  # held keys are no new press
  assert k.update(decode_remote(encode_remote(()))) == set()
  r = decode_remote(encode_remote(lx=2.0, rx=float("nan")))
  assert r.lx == 1.0 and r.rx == 0.0  # clipped, non-finite read as 0
  with pytest.raises(ValueError):
    decode_remote(b"\x00" * 10)

"""Livox CustomMsg: numpy decoding of hand-built CDR and ROS 1 bytes, equal to rosbags' generic deserializer."""

import struct

import numpy as np
import pytest

from omnistair.io import livox
from omnistair.io.ros2 import decode_cloud, typestore


def hand_built_cdr(order: str = "<") -> bytes:
  """Two points, written field by field with CDR's alignment (offsets from the end of the 4-byte header)."""
  enc = b"\x00\x01\x00\x00" if order == "<" else b"\x00\x00\x00\x00"
  body = struct.pack(order + "iII", 7, 250_000_000, 7) + b"mid360\x00"  # stamp, frame_id (its length counts the NUL)
  body += b"\x00" * 5  # from offset 19 to 24: timebase is 8-aligned
  body += struct.pack(order + "QIB", 7_250_000_000, 2, 3) + b"\x00\x00\x00"  # timebase, point_num, lidar_id, rsvd
  body += struct.pack(order + "I", 2)  # the points' sequence length
  body += struct.pack(order + "IfffBBB", 0, 1.0, -2.0, 0.5, 10, 1, 0) + b"\x00"  # 19 bytes + 1 pad to 4-alignment
  body += struct.pack(order + "IfffBBB", 100_000, 3.5, 0.25, -1.0, 200, 2, 3)  # the last point has no pad
  return enc + body


@pytest.mark.parametrize("order", ["<", ">"])
def test_a_hand_built_cdr_message_decodes(order):
  c = livox.decode_cdr(hand_built_cdr(order))
  assert c.t == 7.25 and c.frame_id == "mid360" and c.timebase == 7_250_000_000 and c.lidar_id == 3
  np.testing.assert_array_equal(c.points, np.array([[1.0, -2.0, 0.5], [3.5, 0.25, -1.0]], np.float32))
  assert c.points.dtype == np.float32 and c.points.flags.c_contiguous
  assert c.offset_time.tolist() == [0, 100_000] and c.reflectivity.tolist() == [10, 200]
  assert c.tag.tolist() == [1, 2] and c.line.tolist() == [0, 3]
  np.testing.assert_allclose(c.point_dt, [0.0, 1e-4], atol=1e-12)
  back = typestore().deserialize_cdr(hand_built_cdr(order), livox.MSGTYPE)  # the hand-built layout is CDR's
  assert back.header.frame_id == "mid360" and back.timebase == c.timebase and back.lidar_id == 3
  assert [(p.x, p.y, p.z, p.offset_time, p.line) for p in back.points] == [(1.0, -2.0, 0.5, 0, 0),
                                                                           (3.5, 0.25, -1.0, 100_000, 3)]


def test_a_hand_built_ros1_message_decodes():
  raw = struct.pack("<IIII", 42, 7, 250_000_000, 3) + b"lvx"  # seq, stamp, frame_id without NUL
  raw += struct.pack("<QIB", 7_250_000_000, 2, 3) + b"\x00\x00\x00" + struct.pack("<I", 2)
  raw += struct.pack("<IfffBBB", 0, 1.0, -2.0, 0.5, 10, 1, 0) + struct.pack("<IfffBBB", 100_000, 3.5, 0.25, -1.0,
                                                                             200, 2, 3)  # packed, 19 bytes each
  c = livox.decode_ros1(raw)
  assert typestore("ros1").deserialize_ros1(raw, livox.MSGTYPE).points[1].offset_time == 100_000
  assert c.t == 7.25 and c.frame_id == "lvx" and c.timebase == 7_250_000_000
  np.testing.assert_array_equal(c.points, [[1.0, -2.0, 0.5], [3.5, 0.25, -1.0]])
  assert c.offset_time.tolist() == [0, 100_000] and c.line.tolist() == [0, 3]


def _generic(n: int, seed: int = 0):
  rng = np.random.default_rng(seed)
  ts = typestore().types
  pt = ts[livox.POINT_MSGTYPE]
  pts = rng.normal(size=(n, 3)).astype(np.float32)
  off = rng.integers(0, 100_000_000, n)
  refl, tag, line = rng.integers(0, 256, (3, n))
  points = [pt(offset_time=int(off[i]), x=float(pts[i, 0]), y=float(pts[i, 1]), z=float(pts[i, 2]),
               reflectivity=int(refl[i]), tag=int(tag[i]), line=int(line[i])) for i in range(n)]
  header = ts["std_msgs/msg/Header"](stamp=ts["builtin_interfaces/msg/Time"](sec=1700000000, nanosec=123456789),
                                     frame_id="livox_frame")
  return ts[livox.MSGTYPE](header=header, timebase=1_700_000_000_123_456_789, point_num=n, lidar_id=1,
                           rsvd=np.zeros(3, np.uint8), points=points)


@pytest.mark.parametrize("n", [0, 1, 2, 1000])
def test_decoding_equals_rosbags_generic_deserializer(n):
  msg = _generic(n)
  for encoding, decode in (("cdr", livox.decode_cdr), ("ros1", livox.decode_ros1)):
    store = typestore(encoding)
    if encoding == "cdr":
      raw = store.serialize_cdr(msg, livox.MSGTYPE)
      back = store.deserialize_cdr(raw, livox.MSGTYPE)
    else:
      from omnistair.io.ros2 import _to_ros1

      raw = store.serialize_ros1(_to_ros1(msg, store), livox.MSGTYPE)
      back = store.deserialize_ros1(raw, livox.MSGTYPE)
    c = decode(raw)
    assert c.frame_id == back.header.frame_id and c.timebase == back.timebase and len(c.points) == n
    np.testing.assert_array_equal(c.points, np.array([[p.x, p.y, p.z] for p in back.points], np.float32).reshape(-1, 3))
    for name in ("offset_time", "reflectivity", "tag", "line"):
      assert getattr(c, name).tolist() == [getattr(p, name) for p in back.points]


def test_encode_cdr_writes_what_rosbags_writes():
  msg = _generic(50, seed=3)
  store = typestore()
  c = livox.decode_cdr(store.serialize_cdr(msg, livox.MSGTYPE))
  raw = livox.encode_cdr(c.t, c.frame_id, c.points, c.offset_time, c.timebase, c.reflectivity, lidar_id=1)
  ours = store.deserialize_cdr(raw, livox.MSGTYPE)
  assert [p.offset_time for p in ours.points] == [p.offset_time for p in msg.points]
  assert raw[:len(raw)] == bytes(store.serialize_cdr(store.deserialize_cdr(raw, livox.MSGTYPE), livox.MSGTYPE))


def test_bytes_that_are_no_custom_msg_raise_value_errors_naming_the_problem():
  raw = hand_built_cdr()
  with pytest.raises(ValueError, match="points need"):
    livox.decode_cdr(raw[:-5])
  bad = bytearray(raw)
  bad[4 + 24 + 8:4 + 24 + 12] = struct.pack("<I", 9)  # point_num 9, two points follow
  with pytest.raises(ValueError, match="point_num 9 differs from its 2 points"):
    livox.decode_cdr(bytes(bad))
  with pytest.raises(ValueError, match="too short"):
    livox.decode_cdr(b"\x00\x01\x00\x00")
  bad = bytearray(raw)
  bad[4 + 8:4 + 12] = struct.pack("<I", 10_000)
  with pytest.raises(ValueError, match="frame_id length"):
    livox.decode_cdr(bytes(bad))


def test_a_bag_event_of_a_custom_msg_keeps_each_points_time():
  ev = decode_cloud(hand_built_cdr(), livox.MSGTYPE)
  assert ev.kind == "cloud" and ev.frame_id == "mid360" and ev.points.shape == (2, 3)
  np.testing.assert_allclose(ev.point_dt, [0.0, 1e-4], atol=1e-12)


def test_the_type_is_registered_from_the_definitions_kept_in_the_repo():
  defs = livox.definitions()
  assert "uint32 offset_time" in defs[livox.POINT_MSGTYPE] and "CustomPoint[] points" in defs[livox.MSGTYPE]
  fields = [f[0] for f in typestore().fielddefs[livox.MSGTYPE][1]]
  assert fields == ["header", "timebase", "point_num", "lidar_id", "rsvd", "points"]
  assert "seq" in [f[0] for f in typestore("ros1").fielddefs["std_msgs/msg/Header"][1]]

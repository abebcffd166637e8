"""``livox_ros_driver2/msg/CustomMsg`` (the Livox driver's Mid-360 cloud): numpy decoding of the raw bytes.

The type is registered with rosbags' type stores from the definitions kept in
``omnistair/assets/msgs/livox_ros_driver2/msg`` (:func:`register`), so bags of it are written and read
like any other. Decoding goes straight from the serialized bytes to arrays (the fields before the points
read with :class:`omnistair.io.cdr.CdrReader`, then strided views of the point records, one copy each): the
generic deserializer builds a Python object per point.

Layouts (both read here; ``header`` is ``std_msgs/Header``, ROS 1's with ``seq`` first):

* CDR (ROS 2): 4-byte encapsulation header (byte 1: 1 little-, 0 big-endian), then the fields with
  natural alignment: ``timebase`` uint64 at an 8-aligned offset, ``point_num`` uint32, ``lidar_id``
  uint8, ``rsvd`` uint8[3], the point count uint32, then points of 20 bytes each (offset_time uint32,
  x, y, z float32, reflectivity, tag, line uint8, one pad byte; the last point has no pad byte).
* ROS 1: little-endian, no alignment, no terminating NUL in strings; points of 19 bytes.

``offset_time`` is the point's time after ``timebase`` in nanoseconds: a point was measured at
``timebase + offset_time`` (the header stamp is the driver's publish-side stamp of the frame, usually
``timebase``), which is what a deskew needs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from omnistair.io.cdr import NS_PER_S, CdrReader, CdrWriter, byte_view, seconds_to_stamp, stamp_to_seconds

MSGTYPE = "livox_ros_driver2/msg/CustomMsg"
POINT_MSGTYPE = "livox_ros_driver2/msg/CustomPoint"
MSG_DIR = Path(__file__).resolve().parents[1] / "assets" / "msgs" / "livox_ros_driver2" / "msg"
CDR_POINT_STRIDE = 20
ROS1_POINT_STRIDE = 19


@dataclass(frozen=True)
class LivoxCloud:
  """One decoded CustomMsg."""

  t: float  # header stamp (s)
  frame_id: str
  timebase: int  # ns, time of the first point
  points: np.ndarray  # float32 [N, 3], sensor frame (m)
  offset_time: np.ndarray  # uint32 [N], ns after timebase
  reflectivity: np.ndarray  # uint8 [N]
  tag: np.ndarray  # uint8 [N]
  line: np.ndarray  # uint8 [N]
  lidar_id: int = 0

  @property
  def point_dt(self) -> np.ndarray:
    """Each point's time after the header stamp (s), float64 [N]."""
    return (self.timebase - round(self.t * 1e9) + self.offset_time.astype(np.int64)) * 1e-9


def definitions() -> dict[str, str]:
  """The .msg text of CustomMsg and CustomPoint by ROS 2 type name."""
  return {POINT_MSGTYPE: (MSG_DIR / "CustomPoint.msg").read_text(), MSGTYPE: (MSG_DIR / "CustomMsg.msg").read_text()}


def register(store) -> None:
  """Add CustomMsg and CustomPoint to a rosbags type store (no-op when it has them)."""
  if MSGTYPE in store.types:
    return
  from rosbags.typesys import get_types_from_msg

  types: dict = {}
  for name, text in definitions().items():
    types.update(get_types_from_msg(text, name))
  store.register(types)


def _points(buf, start: int, n: int, stride: int, order: str) -> tuple[np.ndarray, ...]:
  """(xyz float32 [N, 3], offset_time, reflectivity, tag, line) of n point records at start."""
  need = start + (n - 1) * stride + 19 if n else start
  if need > len(buf):
    raise ValueError(f"CustomMsg holds {len(buf)} bytes, its {n} points need {need}")
  if n == 0:
    z = np.zeros(0, np.uint8)
    return np.zeros((0, 3), np.float32), np.zeros(0, np.uint32), z, z.copy(), z.copy()
  xyz = np.ndarray((n, 3), order + "f4", buf, start + 4, (stride, 4)).astype(np.float32)
  off = np.ndarray((n,), order + "u4", buf, start, (stride,)).astype(np.uint32)
  u8 = np.ndarray((n, 3), np.uint8, buf, start + 16, (stride, 1)).copy()
  return xyz, off, u8[:, 0], u8[:, 1], u8[:, 2]


def decode_cdr(raw: bytes | memoryview) -> LivoxCloud:
  """A CDR-serialized (ROS 2) CustomMsg; ValueError names what is wrong with bytes that are not one."""
  buf = byte_view(raw)
  if len(buf) < 4 + 12:
    raise ValueError(f"CustomMsg of {len(buf)} bytes is too short")
  r = CdrReader.of_sample(buf, big_endian=True)
  t, flen = r.stamp(), r.u32()
  if flen == 0 or r.pos + flen > r.end:
    raise ValueError(f"CustomMsg frame_id length {flen} does not fit its {r.end - r.origin} bytes")
  frame_id = bytes(r.take(flen)[:-1]).decode()
  r.align(8)
  if r.pos + 20 > r.end:
    raise ValueError(f"CustomMsg of {len(buf)} bytes ends before its points")
  return _after_frame_id(r, t, frame_id, CDR_POINT_STRIDE)


def decode_ros1(raw: bytes | memoryview) -> LivoxCloud:
  """A ROS 1-serialized CustomMsg (``livox_ros_driver2/CustomMsg`` of a ROS 1 bag)."""
  buf = byte_view(raw)
  if len(buf) < 16:
    raise ValueError(f"CustomMsg of {len(buf)} bytes is too short")
  r = CdrReader(buf, aligned=False)
  _seq, sec, nsec, flen = r.u32(), r.u32(), r.u32(), r.u32()
  if r.pos + flen + 20 > r.end:
    raise ValueError(f"CustomMsg of {len(buf)} bytes ends before its points (frame_id length {flen})")
  frame_id = bytes(r.take(flen)).decode()
  return _after_frame_id(r, stamp_to_seconds(sec, nsec), frame_id, ROS1_POINT_STRIDE)


def _after_frame_id(r: CdrReader, t: float, frame_id: str, stride: int) -> LivoxCloud:
  """The cloud of the fields after the header (timebase first), read by ``r``."""
  timebase, point_num, lidar_id = r.u64(), r.u32(), r.u8()
  r.take(3)  # rsvd
  n = r.u32()
  if n != point_num:
    raise ValueError(f"CustomMsg point_num {point_num} differs from its {n} points")
  xyz, off, refl, tag, line = _points(r.buf, r.pos, n, stride, r.order)
  return LivoxCloud(t, frame_id, int(timebase), xyz, off, refl, tag, line, int(lidar_id))


def point_count_cdr(raw) -> int:
  """The point count of a CDR CustomMsg, read before its points (a little-endian sample)."""
  r = CdrReader.of_sample(raw)
  r.stamp()
  r.string("replace")
  r.u64()  # timebase
  return r.u32()


def encode_cdr(t: float, frame_id: str, points: np.ndarray, offset_time: np.ndarray | None = None,
               timebase: int | None = None, reflectivity: np.ndarray | None = None, lidar_id: int = 0) -> bytes:
  """A little-endian CDR CustomMsg of points [N, 3] (the layout :func:`decode_cdr` reads; for tests,
  benches and :mod:`omnistair.cli.convert`); tag and line are 0."""
  pts = np.asarray(points, np.float32).reshape(-1, 3)
  n = pts.shape[0]
  sec, nsec = seconds_to_stamp(t)
  w = CdrWriter()
  w.stamp(t)
  w.string(frame_id)
  w.u64(sec * NS_PER_S + nsec if timebase is None else int(timebase))
  w.u32(n)  # point_num
  w.u8(lidar_id)
  w.put(b"\x00" * 3)  # rsvd
  w.u32(n)  # the points' sequence length
  rec = np.zeros(n, np.dtype({"names": ["t", "x", "y", "z", "r"], "formats": ["<u4", "<f4", "<f4", "<f4", "u1"],
                              "offsets": [0, 4, 8, 12, 16], "itemsize": CDR_POINT_STRIDE}))
  rec["t"] = 0 if offset_time is None else offset_time
  rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
  rec["r"] = 0 if reflectivity is None else reflectivity
  w.put(rec.tobytes()[:max(0, CDR_POINT_STRIDE * n - 1)])  # the last point has no pad byte
  return w.sample(pad_to=1)

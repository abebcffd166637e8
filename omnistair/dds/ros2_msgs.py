"""ROS 2 topics read and written over DDS without a ROS install: the types, and numpy codecs for them.

A ROS 2 node's topic ``/a/b`` is the DDS topic ``rt/a/b`` of type ``<pkg>::msg::dds_::<Name>_``,
serialized as little-endian XCDR1 (rmw_cyclonedds). The types here are omnistair's own cyclonedds
dataclasses of ``sensor_msgs/PointCloud2``, ``nav_msgs/Odometry`` and Livox's
``livox_ros_driver2/CustomMsg`` (the readers and writers are created with them, so they match the
ROS 2 nodes' by name and structure); samples are decoded straight from the bytes (the generic
deserializer builds a Python object per point: ~230 ms for a 20k-point CustomMsg):

* ``PointCloud2_``: header, then the ``fields`` and the ``data`` bytes viewed with numpy
  (:func:`omnistair.io.ros2.pointcloud2_to_xyz`, any point layout with float x, y, z);
* ``CustomMsg_``: :func:`omnistair.io.livox.decode_cdr`;
* ``Odometry_``: header, child frame, pose (the quaternion is x, y, z, w on the wire; w, x, y, z
  here), twist.

A cloud's point count is read before its points, so an oversized cloud is refused
(:class:`CloudTooLarge`) without touching its data.
"""

# no "from __future__ import annotations": cyclonedds reads the IDL annotations at run time

import struct
from dataclasses import dataclass, field
from types import SimpleNamespace

import cyclonedds.idl as idl
import cyclonedds.idl.annotations as annotate
import cyclonedds.idl.types as types
import numpy as np

from omnistair.dds.layout import ENCAPSULATION_CDR_LE, body
from omnistair.io import livox
from omnistair.io.ros2 import pointcloud2_to_xyz

DEFAULT_CLOUD_TOPIC = "rt/livox/lidar"
"""livox_ros_driver2's ``/livox/lidar`` (PointCloud2 with ``xfer_format`` 0, CustomMsg with 1)."""
DEFAULT_ODOM_TOPIC = "rt/dlio/odom_node/odom"
"""DLIO's ``/dlio/odom_node/odom``."""


def ros_topic(name: str) -> str:
  """The DDS topic of a ROS 2 topic name (``/livox/lidar`` -> ``rt/livox/lidar``); ``rt/...`` is kept."""
  return name if name.startswith("rt/") else "rt/" + name.lstrip("/")


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Time_(idl.IdlStruct, typename="builtin_interfaces.msg.dds_.Time_"):
  sec: types.int32 = 0
  nanosec: types.uint32 = 0


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Header_(idl.IdlStruct, typename="std_msgs.msg.dds_.Header_"):
  stamp: Time_ = field(default_factory=Time_)
  frame_id: str = ""


@dataclass
@annotate.final
@annotate.autoid("sequential")
class PointField_(idl.IdlStruct, typename="sensor_msgs.msg.dds_.PointField_"):
  name: str = ""
  offset: types.uint32 = 0
  datatype: types.uint8 = 0
  count: types.uint32 = 0


@dataclass
@annotate.final
@annotate.autoid("sequential")
class PointCloud2_(idl.IdlStruct, typename="sensor_msgs.msg.dds_.PointCloud2_"):
  header: Header_ = field(default_factory=Header_)
  height: types.uint32 = 0
  width: types.uint32 = 0
  fields: types.sequence[PointField_] = field(default_factory=list)
  is_bigendian: bool = False
  point_step: types.uint32 = 0
  row_step: types.uint32 = 0
  data: types.sequence[types.uint8] = field(default_factory=list)
  is_dense: bool = False


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Point_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.Point_"):
  x: types.float64 = 0.0
  y: types.float64 = 0.0
  z: types.float64 = 0.0


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Quaternion_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.Quaternion_"):
  x: types.float64 = 0.0
  y: types.float64 = 0.0
  z: types.float64 = 0.0
  w: types.float64 = 1.0


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Vector3_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.Vector3_"):
  x: types.float64 = 0.0
  y: types.float64 = 0.0
  z: types.float64 = 0.0


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Pose_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.Pose_"):
  position: Point_ = field(default_factory=Point_)
  orientation: Quaternion_ = field(default_factory=Quaternion_)


@dataclass
@annotate.final
@annotate.autoid("sequential")
class PoseWithCovariance_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.PoseWithCovariance_"):
  pose: Pose_ = field(default_factory=Pose_)
  covariance: types.array[types.float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Twist_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.Twist_"):
  linear: Vector3_ = field(default_factory=Vector3_)
  angular: Vector3_ = field(default_factory=Vector3_)


@dataclass
@annotate.final
@annotate.autoid("sequential")
class TwistWithCovariance_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.TwistWithCovariance_"):
  twist: Twist_ = field(default_factory=Twist_)
  covariance: types.array[types.float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Odometry_(idl.IdlStruct, typename="nav_msgs.msg.dds_.Odometry_"):
  header: Header_ = field(default_factory=Header_)
  child_frame_id: str = ""
  pose: PoseWithCovariance_ = field(default_factory=PoseWithCovariance_)
  twist: TwistWithCovariance_ = field(default_factory=TwistWithCovariance_)


@dataclass
@annotate.final
@annotate.autoid("sequential")
class CustomPoint_(idl.IdlStruct, typename="livox_ros_driver2.msg.dds_.CustomPoint_"):
  offset_time: types.uint32 = 0
  x: types.float32 = 0.0
  y: types.float32 = 0.0
  z: types.float32 = 0.0
  reflectivity: types.uint8 = 0
  tag: types.uint8 = 0
  line: types.uint8 = 0


@dataclass
@annotate.final
@annotate.autoid("sequential")
class CustomMsg_(idl.IdlStruct, typename="livox_ros_driver2.msg.dds_.CustomMsg_"):
  header: Header_ = field(default_factory=Header_)
  timebase: types.uint64 = 0
  point_num: types.uint32 = 0
  lidar_id: types.uint8 = 0
  rsvd: types.array[types.uint8, 3] = field(default_factory=lambda: [0, 0, 0])
  points: types.sequence[CustomPoint_] = field(default_factory=list)


class CloudTooLarge(ValueError):
  """A cloud with more points than the reader takes (refused before its points are read)."""


# ---------------------------------------------------------------------------- CDR cursor
class _In:
  """Sequential little-endian XCDR1 reads of a body (alignment from the body's start)."""

  def __init__(self, b: np.ndarray):
    self.b, self.mv, self.pos = b, memoryview(b), 0

  def _take(self, fmt: str, size: int, align: int):
    self.pos = (self.pos + align - 1) // align * align
    if self.pos + size > len(self.mv):
      raise ValueError(f"CDR sample of {len(self.mv)} body bytes ends at {self.pos} before a {fmt!r} field")
    v = struct.unpack_from("<" + fmt, self.mv, self.pos)
    self.pos += size
    return v

  def u8(self) -> int:
    return self._take("B", 1, 1)[0]

  def u32(self) -> int:
    return self._take("I", 4, 4)[0]

  def i32(self) -> int:
    return self._take("i", 4, 4)[0]

  def f64(self, n: int) -> tuple:
    return self._take(f"{n}d", 8 * n, 8)

  def string(self) -> str:
    n = self.u32()
    if n == 0 or self.pos + n > len(self.mv):
      raise ValueError(f"CDR string of length {n} does not fit the sample")
    s = bytes(self.mv[self.pos:self.pos + n - 1]).decode("utf-8", "replace")
    self.pos += n
    return s

  def stamp(self) -> float:
    sec = self.i32()
    return sec + 1e-9 * self.u32()


class _Out:
  """Sequential little-endian XCDR1 writes (alignment from the body's start)."""

  def __init__(self):
    self.parts: list[bytes] = []
    self.pos = 0

  def _put(self, data: bytes, align: int) -> None:
    pad = -self.pos % align
    if pad:
      self.parts.append(b"\x00" * pad)
    self.parts.append(data)
    self.pos += pad + len(data)

  def u8(self, v: int) -> None:
    self._put(struct.pack("<B", v), 1)

  def u32(self, v: int) -> None:
    self._put(struct.pack("<I", v), 4)

  def f64(self, *v: float) -> None:
    self._put(struct.pack(f"<{len(v)}d", *v), 8)

  def string(self, s: str) -> None:
    e = s.encode() + b"\x00"
    self.u32(len(e))
    self._put(e, 1)

  def stamp(self, t: float) -> None:
    sec = int(np.floor(t))
    nsec = int(round((t - sec) * 1e9))
    if nsec >= 1_000_000_000:
      sec, nsec = sec + 1, nsec - 1_000_000_000
    self._put(struct.pack("<iI", sec, nsec), 4)

  def sample(self) -> bytes:
    b = b"".join(self.parts)
    return ENCAPSULATION_CDR_LE + b + b"\x00" * (-len(b) % 4)


# ---------------------------------------------------------------------------- Odometry_
@dataclass(frozen=True)
class OdometryMsg:
  t: float  # header stamp (s)
  frame_id: str
  child_frame_id: str
  pos: np.ndarray  # [3]
  quat: np.ndarray  # [4] w, x, y, z
  lin_vel: np.ndarray  # [3] twist.linear (child frame in ROS)
  ang_vel: np.ndarray  # [3]


def decode_odometry(raw) -> OdometryMsg:
  """A serialized ``Odometry_`` (values as sent, not checked); ValueError when it is not one."""
  r = _In(body(raw))
  t = r.stamp()
  frame = r.string()
  child = r.string()
  p = r.f64(3)
  x, y, z, w = r.f64(4)
  r.f64(36)
  lin, ang = r.f64(3), r.f64(3)
  return OdometryMsg(t, frame, child, np.array(p), np.array([w, x, y, z]), np.array(lin), np.array(ang))


def encode_odometry(t: float, pos, quat_wxyz, frame_id: str = "odom", child_frame_id: str = "pelvis",
                    lin_vel=(0.0, 0.0, 0.0), ang_vel=(0.0, 0.0, 0.0)) -> bytes:
  o = _Out()
  o.stamp(t)
  o.string(frame_id)
  o.string(child_frame_id)
  w, x, y, z = (float(v) for v in quat_wxyz)
  o.f64(*(float(v) for v in pos))
  o.f64(x, y, z, w)
  o.f64(*([0.0] * 36))
  o.f64(*(float(v) for v in lin_vel))
  o.f64(*(float(v) for v in ang_vel))
  o.f64(*([0.0] * 36))
  return o.sample()


# ---------------------------------------------------------------------------- PointCloud2_
@dataclass(frozen=True)
class CloudMsg:
  t: float  # header stamp (s)
  frame_id: str
  points: np.ndarray  # float32 [N, 3]
  point_dt: np.ndarray | None = None  # [N] s after t (Livox CustomMsg)


def decode_pointcloud2(raw, max_points: int | None = None) -> CloudMsg:
  """x, y, z of a serialized ``PointCloud2_``; :class:`CloudTooLarge` beyond ``max_points`` (before the
  points are read), ValueError for bytes that are not a cloud."""
  b = body(raw)
  r = _In(b)
  t = r.stamp()
  frame = r.string()
  height, width = r.u32(), r.u32()
  n = height * width
  if max_points is not None and n > max_points:
    raise CloudTooLarge(f"PointCloud2 of {n} points (limit {max_points})")
  fields = []
  for _ in range(r.u32()):
    if len(fields) > 64:
      raise ValueError("PointCloud2 with more than 64 fields")
    name = r.string()
    fields.append(SimpleNamespace(name=name, offset=r.u32(), datatype=r.u8(), count=r.u32()))
  big = bool(r.u8())
  point_step, _row_step = r.u32(), r.u32()
  size = r.u32()
  if r.pos + size > b.size:
    raise ValueError(f"PointCloud2 data of {size} bytes does not fit the sample's {b.size - r.pos}")
  data = b[r.pos:r.pos + size]
  msg = SimpleNamespace(fields=fields, width=width, height=height, data=data, point_step=point_step,
                        is_bigendian=big)
  return CloudMsg(t, frame, pointcloud2_to_xyz(msg))


def encode_pointcloud2(t: float, points: np.ndarray, frame_id: str = "mid360") -> bytes:
  """A dense float32 x, y, z ``PointCloud2_`` of points [N, 3]."""
  pts = np.ascontiguousarray(points, dtype="<f4").reshape(-1, 3)
  o = _Out()
  o.stamp(t)
  o.string(frame_id)
  o.u32(1)
  o.u32(pts.shape[0])
  o.u32(3)
  for i, k in enumerate("xyz"):
    o.string(k)
    o.u32(4 * i)
    o.u8(7)  # FLOAT32
    o.u32(1)
  o.u8(0)  # little-endian
  o.u32(12)
  o.u32(12 * pts.shape[0])
  o.u32(pts.nbytes)
  o._put(pts.tobytes(), 1)
  o.u8(1)  # is_dense
  return o.sample()


def livox_point_count(raw) -> int:
  """The point count of a serialized ``CustomMsg_`` (read before its points)."""
  r = _In(body(raw))
  r.stamp()
  r.string()
  r.pos = (r.pos + 7) // 8 * 8 + 8  # timebase (uint64)
  return r.u32()


def decode_custommsg(raw, max_points: int | None = None) -> CloudMsg:
  """A serialized ``CustomMsg_`` with :func:`omnistair.io.livox.decode_cdr` (per-point times kept)."""
  if max_points is not None:
    n = livox_point_count(raw)
    if n > max_points:
      raise CloudTooLarge(f"CustomMsg of {n} points (limit {max_points})")
  c = livox.decode_cdr(raw)
  return CloudMsg(c.t, c.frame_id, c.points, c.point_dt)

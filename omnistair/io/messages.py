"""The ROS 2 messages omnistair reads and writes, as numpy: codecs of their CDR bytes, for DDS and bags alike.

Decoding goes straight from the serialized bytes to arrays (a generic deserializer builds a Python object
per point: ~230 ms for a 20k-point CustomMsg). Samples are little-endian XCDR1 (what rmw_cyclonedds sends):

* ``sensor_msgs/PointCloud2``: header, then the ``fields`` and the ``data`` bytes viewed with numpy
  (:func:`pointcloud2_to_xyz`, any point layout with x, y, z);
* ``livox_ros_driver2/CustomMsg``: :func:`omnistair.io.livox.decode_cdr` (per-point times kept);
* ``nav_msgs/Odometry``: header, child frame, pose (the quaternion is x, y, z, w on the wire; w, x, y, z
  here), twist.

A cloud's point count is read before its points, so an oversized cloud is refused (:class:`CloudTooLarge`)
without touching its data. :mod:`omnistair.dds.ros2_msgs` holds the DDS types these bytes are samples of.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from omnistair.io import livox
from omnistair.io.cdr import CdrReader, CdrWriter

POINTFIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
"""numpy dtype of each ``sensor_msgs/PointField`` datatype."""


class CloudTooLarge(ValueError):
  """A cloud with more points than the reader takes (refused before its points are read)."""


def pointcloud2_to_xyz(msg) -> np.ndarray:
  """x, y, z of a PointCloud2 (any object with its ``fields``, ``width``, ``height``, ``point_step``,
  ``is_bigendian`` and ``data``) as float32 [N, 3] (vectorized view of the packed buffer).

  Raises ValueError naming the problem when x, y or z is missing or the buffer is short.
  """
  fields = {f.name: f for f in msg.fields}
  missing = [k for k in ("x", "y", "z") if k not in fields]
  if missing:
    raise ValueError(f"PointCloud2 has no field(s) {missing}; fields are {sorted(fields)}")
  n = int(msg.width) * int(msg.height)
  data = np.asarray(msg.data, dtype=np.uint8)
  if data.size < n * msg.point_step:
    raise ValueError(f"PointCloud2 buffer holds {data.size} bytes, {n} points of {msg.point_step} need more")
  order = ">" if msg.is_bigendian else "<"
  names, formats, offsets = [], [], []
  for k in ("x", "y", "z"):
    f = fields[k]
    if f.datatype not in POINTFIELD_DTYPES:
      raise ValueError(f"PointCloud2 field {k!r} has unknown datatype {f.datatype}")
    if f.offset + np.dtype(POINTFIELD_DTYPES[f.datatype]).itemsize > msg.point_step:
      raise ValueError(f"PointCloud2 field {k!r} at offset {f.offset} lies outside its {msg.point_step}-byte point")
    names.append(k)
    formats.append(order + POINTFIELD_DTYPES[f.datatype])
    offsets.append(f.offset)
  dt = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": msg.point_step})
  rec = data[: n * msg.point_step].view(dt)
  return np.column_stack([rec["x"], rec["y"], rec["z"]]).astype(np.float32)


# ---------------------------------------------------------------------------- nav_msgs/Odometry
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
  """A serialized Odometry (values as sent, not checked); ValueError when it is not one."""
  r = CdrReader.of_sample(raw)
  t = r.stamp()
  frame = r.string("replace")
  child = r.string("replace")
  p = r.f64(3)
  x, y, z, w = r.f64(4)
  r.f64(36)
  lin, ang = r.f64(3), r.f64(3)
  return OdometryMsg(t, frame, child, np.array(p), np.array([w, x, y, z]), np.array(lin), np.array(ang))


def encode_odometry(t: float, pos, quat_wxyz, frame_id: str = "odom", child_frame_id: str = "pelvis",
                    lin_vel=(0.0, 0.0, 0.0), ang_vel=(0.0, 0.0, 0.0)) -> bytes:
  """A serialized Odometry (covariances zero), padded as a DDS DataWriter sends it."""
  o = CdrWriter()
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


# ---------------------------------------------------------------------------- clouds
@dataclass(frozen=True)
class CloudMsg:
  t: float  # header stamp (s)
  frame_id: str
  points: np.ndarray  # float32 [N, 3]
  point_dt: np.ndarray | None = None  # [N] s after t (Livox CustomMsg)


def decode_pointcloud2(raw, max_points: int | None = None) -> CloudMsg:
  """x, y, z of a serialized PointCloud2; :class:`CloudTooLarge` beyond ``max_points`` (before the points are
  read), ValueError for bytes that are not a cloud."""
  r = CdrReader.of_sample(raw)
  t = r.stamp()
  frame = r.string("replace")
  height, width = r.u32(), r.u32()
  n = height * width
  if max_points is not None and n > max_points:
    raise CloudTooLarge(f"PointCloud2 of {n} points (limit {max_points})")
  fields = []
  for _ in range(r.u32()):
    if len(fields) > 64:
      raise ValueError("PointCloud2 with more than 64 fields")
    name = r.string("replace")
    fields.append(SimpleNamespace(name=name, offset=r.u32(), datatype=r.u8(), count=r.u32()))
  big = bool(r.u8())
  point_step, _row_step = r.u32(), r.u32()
  size = r.u32()
  if r.pos + size > r.end:
    raise ValueError(f"PointCloud2 data of {size} bytes does not fit the sample's {r.end - r.pos}")
  data = np.frombuffer(r.take(size), np.uint8)
  msg = SimpleNamespace(fields=fields, width=width, height=height, data=data, point_step=point_step,
                        is_bigendian=big)
  return CloudMsg(t, frame, pointcloud2_to_xyz(msg))


def encode_pointcloud2(t: float, points: np.ndarray, frame_id: str = "mid360") -> bytes:
  """A dense float32 x, y, z PointCloud2 of points [N, 3], padded as a DDS DataWriter sends it."""
  pts = np.ascontiguousarray(points, dtype="<f4").reshape(-1, 3)
  o = CdrWriter()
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
  o.put(pts.tobytes())
  o.u8(1)  # is_dense
  return o.sample()


def decode_custommsg(raw, max_points: int | None = None) -> CloudMsg:
  """A serialized CustomMsg with :func:`omnistair.io.livox.decode_cdr` (per-point times kept);
  :class:`CloudTooLarge` beyond ``max_points`` (before the points are read)."""
  if max_points is not None:
    n = livox.point_count_cdr(raw)
    if n > max_points:
      raise CloudTooLarge(f"CustomMsg of {n} points (limit {max_points})")
  c = livox.decode_cdr(raw)
  return CloudMsg(c.t, c.frame_id, c.points, c.point_dt)

"""ROS 2 bag I/O (rosbags, pure Python): PointCloud2 and Odometry in and out.

Only the message conversions and the bag walk live here; the replay loop is in
:mod:`omnistair.replay`.
"""

from __future__ import annotations

import errno
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from omnistair.errors import InputFileError

_TYPESTORE = None

_PF_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def typestore():
  """The ROS 2 Humble type store (messages used here are identical in later distributions)."""
  global _TYPESTORE
  if _TYPESTORE is None:
    from rosbags.typesys import Stores, get_typestore

    _TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
  return _TYPESTORE


def stamp_to_s(stamp) -> float:
  return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def _stamp(t: float):
  ts = typestore().types
  sec = int(np.floor(t))
  return ts["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000)


def pointcloud2_to_xyz(msg) -> np.ndarray:
  """x, y, z of a PointCloud2 as float32 [N, 3] (vectorized view of the packed buffer).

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
    if f.datatype not in _PF_DTYPES:
      raise ValueError(f"PointCloud2 field {k!r} has unknown datatype {f.datatype}")
    names.append(k)
    formats.append(order + _PF_DTYPES[f.datatype])
    offsets.append(f.offset)
  dt = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": msg.point_step})
  rec = data[: n * msg.point_step].view(dt)
  return np.column_stack([rec["x"], rec["y"], rec["z"]]).astype(np.float32)


def xyz_to_pointcloud2(points: np.ndarray, t: float, frame_id: str):
  """A dense float32 x, y, z PointCloud2 of [N, 3] points."""
  ts = typestore().types
  pts = np.ascontiguousarray(points, dtype="<f4")
  fields = [ts["sensor_msgs/msg/PointField"](name=k, offset=4 * i, datatype=7, count=1) for i, k in enumerate("xyz")]
  header = ts["std_msgs/msg/Header"](stamp=_stamp(t), frame_id=frame_id)
  return ts["sensor_msgs/msg/PointCloud2"](header=header, height=1, width=pts.shape[0], fields=fields,
                                          is_bigendian=False, point_step=12, row_step=12 * pts.shape[0],
                                          data=pts.view(np.uint8).reshape(-1), is_dense=True)


def odometry_to_pose(msg) -> tuple[float, np.ndarray, np.ndarray]:
  """(t, position [3], quaternion [4] wxyz) of a nav_msgs/Odometry."""
  p, q = msg.pose.pose.position, msg.pose.pose.orientation
  return stamp_to_s(msg.header.stamp), np.array([p.x, p.y, p.z]), np.array([q.w, q.x, q.y, q.z])


def pose_to_odometry(t: float, pos: np.ndarray, quat: np.ndarray, frame_id: str = "odom", child: str = "pelvis"):
  ts = typestore().types
  g = "geometry_msgs/msg/"
  pose = ts[g + "Pose"](position=ts[g + "Point"](x=float(pos[0]), y=float(pos[1]), z=float(pos[2])),
                        orientation=ts[g + "Quaternion"](w=float(quat[0]), x=float(quat[1]), y=float(quat[2]),
                                                          z=float(quat[3])))
  zero = ts[g + "Vector3"](x=0.0, y=0.0, z=0.0)
  return ts["nav_msgs/msg/Odometry"](
    header=ts["std_msgs/msg/Header"](stamp=_stamp(t), frame_id=frame_id), child_frame_id=child,
    pose=ts[g + "PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
    twist=ts[g + "TwistWithCovariance"](twist=ts[g + "Twist"](linear=zero, angular=zero), covariance=np.zeros(36)))


@dataclass(frozen=True)
class BagEvent:
  """One message of interest, in bag order: kind is 'cloud' or 'odom'."""

  kind: str
  t: float  # header stamp (s)
  points: np.ndarray | None = None  # [N, 3] for clouds
  pos: np.ndarray | None = None  # [3] for odometry
  quat: np.ndarray | None = None  # [4] wxyz for odometry
  frame_id: str = ""


class BagError(InputFileError):
  """A path given as a ROS 2 bag is not one, or lacks a topic asked for; the message names it."""


def open_bag(path: str | Path):
  """An opened rosbags Reader of the bag folder ``path``.

  Raises FileNotFoundError (with its filename) when nothing is at ``path`` and :class:`BagError`
  when what is there is not a readable ROS 2 bag.
  """
  from rosbags.rosbag2 import Reader
  from rosbags.rosbag2.errors import ReaderError

  path = Path(path)
  if not path.exists():
    raise FileNotFoundError(errno.ENOENT, "bag not found", str(path))
  if path.is_dir() and not (path / "metadata.yaml").exists():
    raise BagError(f"{path}: not a ROS 2 bag folder (it has no metadata.yaml)")
  try:
    reader = Reader(path)
    reader.open()
  except (OSError, ReaderError, KeyError, ValueError) as e:
    raise BagError(f"{path}: not a readable ROS 2 bag folder ({type(e).__name__}: {e})") from e
  return reader


def read_bag(path: str | Path, cloud_topic: str, odom_topic: str, stats: dict | None = None) -> Iterator[BagEvent]:
  """Clouds and odometry of a ROS 2 bag in recording order; undecodable messages are counted and skipped.

  The bag is opened and its topics checked at the call (see :func:`open_bag`; a missing topic is a
  :class:`BagError`), before the first event is asked for.
  """
  stats = {} if stats is None else stats
  stats.setdefault("bad_messages", 0)
  reader = open_bag(path)
  topics = {c.topic: c for c in reader.connections}
  for topic in (cloud_topic, odom_topic):
    if topic not in topics:
      reader.close()
      raise BagError(f"{path}: no topic {topic!r}; topics are {sorted(topics)}")
  return _events(reader, [topics[cloud_topic], topics[odom_topic]], cloud_topic, stats)


def _events(reader, conns: list, cloud_topic: str, stats: dict) -> Iterator[BagEvent]:
  store = typestore()
  try:
    for conn, _, raw in reader.messages(connections=conns):
      try:
        msg = store.deserialize_cdr(raw, conn.msgtype)
        if conn.topic == cloud_topic:
          yield BagEvent("cloud", stamp_to_s(msg.header.stamp), points=pointcloud2_to_xyz(msg),
                         frame_id=msg.header.frame_id)
        else:
          t, pos, quat = odometry_to_pose(msg)
          yield BagEvent("odom", t, pos=pos, quat=quat, frame_id=msg.header.frame_id)
      except (ValueError, KeyError, AssertionError, IndexError) as e:
        stats["bad_messages"] += 1
        stats["last_error"] = f"{conn.topic}: {e}"
  finally:
    reader.close()


class BagWriter:
  """Writes PointCloud2 and Odometry messages to a new ROS 2 bag (sqlite3, version 8)."""

  def __init__(self, path: str | Path, topics: dict[str, str]):
    from rosbags.rosbag2 import Writer

    self._writer = Writer(Path(path), version=8)
    self._writer.open()
    self._conns = {topic: self._writer.add_connection(topic, msgtype, typestore=typestore())
                   for topic, msgtype in topics.items()}

  def write(self, topic: str, msg, t: float) -> None:
    conn = self._conns[topic]
    self._writer.write(conn, int(round(t * 1e9)), typestore().serialize_cdr(msg, conn.msgtype))

  def close(self) -> None:
    self._writer.close()

  def __enter__(self) -> "BagWriter":
    return self

  def __exit__(self, *exc) -> None:
    self.close()

"""ROS bags in and out (rosbags, pure Python): clouds and poses of a bag as :class:`BagEvent`, and a writer.

Reading (:func:`read_bag`) takes ROS 2 bags (sqlite3 or mcap) and ROS 1 bags alike, through the
damage-tolerant storage readers of :mod:`omnistair.io.bag`. Cloud topics may be
``sensor_msgs/msg/PointCloud2`` (x, y, z viewed with numpy, :mod:`omnistair.io.messages`) or
``livox_ros_driver2/msg/CustomMsg`` (decoded with numpy, per-point times kept, :mod:`omnistair.io.livox`);
pose topics ``nav_msgs/msg/Odometry``, ``geometry_msgs/msg/PoseStamped`` or
``geometry_msgs/msg/PoseWithCovarianceStamped``. The requested
topics and their types are checked against the bag before anything is read. A message that does not
deserialize is counted (``bad_messages``, the last reason in ``bad_message``) and skipped.

Only the message conversions and the bag walk live here; the replay loop is in :mod:`omnistair.replay`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from omnistair.io import grid_map, livox
from omnistair.io.bag import Bag, open_storage
from omnistair.io.cdr import seconds_to_stamp, stamp_to_seconds
from omnistair.io.messages import pointcloud2_to_xyz
from omnistair.io.storage_base import DECODE_ERRORS, BagError, TopicInfo

__all__ = ["BagError", "BagEvent", "BagWriter", "CLOUD_TYPES", "POSE_TYPES", "open_bag", "read_bag"]

_STORES: dict[str, object] = {}

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
CLOUD_TYPES = (POINTCLOUD2, livox.MSGTYPE)
"""Message types a cloud topic may have."""
POSE_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped")
"""Message types a pose (odometry) topic may have."""


def typestore(encoding: str = "cdr"):
  """The rosbags type store of ``encoding``: ROS 2 Humble for 'cdr' (the messages used here are identical
  in later distributions), ROS 1 Noetic for 'ros1'; both with the Livox CustomMsg, the ROS 2 one with
  grid_map's GridMap (:mod:`omnistair.io.grid_map`; ROS 1's GridMap is another message)."""
  if encoding not in _STORES:
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE if encoding == "cdr" else Stores.ROS1_NOETIC)
    livox.register(store)
    if encoding == "cdr":
      grid_map.register(store)
    _STORES[encoding] = store
  return _STORES[encoding]


def _serde_errors() -> tuple[type[BaseException], ...]:
  from rosbags.serde import SerdeError

  return (SerdeError, TypeError, AssertionError, *DECODE_ERRORS)


def stamp_to_s(stamp) -> float:
  """Float seconds of a ``builtin_interfaces/Time`` object."""
  return stamp_to_seconds(stamp.sec, stamp.nanosec)


def _stamp(t: float):
  sec, nanosec = seconds_to_stamp(t)
  return typestore().types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def xyz_to_pointcloud2(points: np.ndarray, t: float, frame_id: str):
  """A dense float32 x, y, z PointCloud2 of [N, 3] points."""
  ts = typestore().types
  pts = np.ascontiguousarray(points, dtype="<f4")
  fields = [ts["sensor_msgs/msg/PointField"](name=k, offset=4 * i, datatype=7, count=1) for i, k in enumerate("xyz")]
  header = ts["std_msgs/msg/Header"](stamp=_stamp(t), frame_id=frame_id)
  return ts["sensor_msgs/msg/PointCloud2"](header=header, height=1, width=pts.shape[0], fields=fields,
                                          is_bigendian=False, point_step=12, row_step=12 * pts.shape[0],
                                          data=pts.view(np.uint8).reshape(-1), is_dense=True)


def _pose_of(msg, msgtype: str) -> tuple[float, np.ndarray, np.ndarray]:
  """(t, position, quaternion wxyz) of any of :data:`POSE_TYPES`."""
  pose = msg.pose if msgtype == "geometry_msgs/msg/PoseStamped" else msg.pose.pose
  p, q = pose.position, pose.orientation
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
  point_dt: np.ndarray | None = None  # [N] s after t at which each point was measured (Livox CustomMsg)


def decode_cloud(raw: bytes, msgtype: str, encoding: str = "cdr") -> BagEvent:
  """A cloud message's event (points in the message's frame); raises on bytes that are not one."""
  if msgtype == livox.MSGTYPE:
    c = livox.decode_cdr(raw) if encoding == "cdr" else livox.decode_ros1(raw)
    return BagEvent("cloud", c.t, points=c.points, frame_id=c.frame_id, point_dt=c.point_dt)
  store = typestore(encoding)
  msg = store.deserialize_cdr(raw, msgtype) if encoding == "cdr" else store.deserialize_ros1(raw, msgtype)
  return BagEvent("cloud", stamp_to_s(msg.header.stamp), points=pointcloud2_to_xyz(msg), frame_id=msg.header.frame_id)


def decode_pose(raw: bytes, msgtype: str, encoding: str = "cdr") -> BagEvent:
  """A pose message's event (position and wxyz quaternion as recorded, not checked)."""
  store = typestore(encoding)
  msg = store.deserialize_cdr(raw, msgtype) if encoding == "cdr" else store.deserialize_ros1(raw, msgtype)
  t, pos, quat = _pose_of(msg, msgtype)
  return BagEvent("odom", t, pos=pos, quat=quat, frame_id=msg.header.frame_id)


def open_bag(path: str | Path, stats: dict | None = None) -> Bag:
  """The bag at ``path`` opened (:func:`omnistair.io.bag.open_storage`)."""
  return open_storage(path, stats)


def describe_topics(bag: Bag) -> str:
  """The bag's topics with type and readable message count, for one-line messages."""
  items = [f"{t.topic} ({t.msgtype}, {bag.count(t.topic)})" for t in sorted(bag.topics.values(), key=lambda x: x.topic)]
  return ", ".join(items) if items else "none"


def check_topics(bag: Bag, wanted: dict[str, tuple[tuple[str, ...], str]]) -> dict[str, TopicInfo]:
  """The topics asked for (name -> (allowed types, what it is for)); a :class:`BagError` listing the bag's
  topics and types when one is missing, of another type, or in a serialization not read here."""
  out, problems = {}, []
  for topic, (types, what) in wanted.items():
    info = bag.topics.get(topic)
    if info is None:
      problems.append(f"no topic {topic!r}")
    elif info.msgtype not in types:
      problems.append(f"topic {topic!r} is {info.msgtype}, not a {what} type ({' or '.join(types)})")
    elif info.encoding not in ("cdr", "ros1"):
      problems.append(f"topic {topic!r} is serialized as {info.encoding!r}, not CDR")
    else:
      out[topic] = info
  if problems:
    raise BagError(f"{bag.path}: {'; '.join(problems)}; the bag's topics (type, readable messages) are "
                   f"{describe_topics(bag)}")
  return out


def read_bag(path: str | Path, cloud_topic: str, odom_topic: str, stats: dict | None = None) -> Iterator[BagEvent]:
  """Clouds and poses of a bag in recording order; undecodable messages are counted and skipped.

  The bag is opened and its topics checked at the call (see :func:`check_topics`), before the first event
  is asked for. ``stats`` receives ``bad_messages`` (and ``bad_message``, the last reason), the storage
  counters of :mod:`omnistair.io.bag` and ``topics`` (each requested topic's type).
  """
  stats = {} if stats is None else stats
  stats.setdefault("bad_messages", 0)
  bag = open_bag(path, stats)
  try:
    infos = check_topics(bag, {cloud_topic: (CLOUD_TYPES, "cloud"), odom_topic: (POSE_TYPES, "pose")})
  except BaseException:
    bag.close()
    raise
  stats["topics"] = {t: i.msgtype for t, i in infos.items()}
  stats["storage"] = bag.kind
  return _events(bag, infos, cloud_topic, stats)


def _events(bag: Bag, infos: dict[str, TopicInfo], cloud_topic: str, stats: dict) -> Iterator[BagEvent]:
  errors = _serde_errors()
  try:
    for topic, _, raw in bag.messages(list(infos)):
      info = infos[topic]
      try:
        if topic == cloud_topic:
          yield decode_cloud(raw, info.msgtype, info.encoding)
        else:
          yield decode_pose(raw, info.msgtype, info.encoding)
      except errors as e:
        stats["bad_messages"] += 1
        stats["bad_message"] = f"{topic}: {type(e).__name__}: {e}"[:300]
  finally:
    bag.close()


def _to_ros1(msg, store):
  """A ROS 2 message object rebuilt with the ROS 1 type store's classes (``std_msgs/Header`` gains seq = 0)."""
  if not dataclasses.is_dataclass(msg):
    if isinstance(msg, list):
      return [_to_ros1(m, store) for m in msg]
    return msg
  cls = store.types[msg.__msgtype__]
  kw = {f.name: _to_ros1(getattr(msg, f.name), store) for f in dataclasses.fields(msg) if f.name != "__msgtype__"}
  if msg.__msgtype__ == "std_msgs/msg/Header":
    kw["seq"] = 0
  return cls(**kw)


class BagWriter:
  """Writes messages to a new bag: ROS 2 (storage 'sqlite3', version 8, or 'mcap') or ROS 1 ('ros1', a
  ``.bag`` file). Messages are given as ROS 2 objects (:func:`xyz_to_pointcloud2`, :func:`pose_to_odometry`)
  or as serialized CDR samples (:func:`omnistair.io.livox.encode_cdr`, :func:`omnistair.io.grid_map.encode_grid_map`,
  any sample a DDS reader took), written as they are to a ROS 2 bag. ``grid_map_msgs/msg/GridMap`` goes to
  ROS 2 bags only (ValueError for 'ros1')."""

  def __init__(self, path: str | Path, topics: dict[str, str], storage: str = "sqlite3"):
    self.storage = storage
    path = Path(path)
    if storage == "ros1" and grid_map.GRID_MAP_MSGTYPE in topics.values():
      raise ValueError(f"{grid_map.GRID_MAP_MSGTYPE} is written to ROS 2 bags only (storage 'sqlite3' or 'mcap')")
    if storage == "ros1":
      from rosbags.rosbag1 import Writer as Writer1

      self._writer = Writer1(path)
      self._writer.open()
      store = typestore("ros1")
    elif storage in ("sqlite3", "mcap"):
      from rosbags.rosbag2 import StoragePlugin, Writer

      plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
      self._writer = Writer(path, version=8, storage_plugin=plugin)
      self._writer.open()
      store = typestore()
    else:
      raise ValueError(f"storage must be 'sqlite3', 'mcap' or 'ros1', got {storage!r}")
    self._conns = {topic: self._writer.add_connection(topic, msgtype, typestore=store)
                   for topic, msgtype in topics.items()}

  def write(self, topic: str, msg, t: float) -> None:
    """Write ``msg`` (a ROS 2 message object, or CDR bytes) on ``topic`` with receive time ``t`` (s)."""
    conn = self._conns[topic]
    if self.storage == "ros1":
      store1 = typestore("ros1")
      if isinstance(msg, (bytes, bytearray, memoryview)):
        msg = typestore().deserialize_cdr(bytes(msg), conn.msgtype)
      data = store1.serialize_ros1(_to_ros1(msg, store1), conn.msgtype)
    elif isinstance(msg, (bytes, bytearray, memoryview)):
      data = bytes(msg)
    else:
      data = typestore().serialize_cdr(msg, conn.msgtype)
    self._writer.write(conn, int(round(t * 1e9)), data)

  def close(self) -> None:
    self._writer.close()

  def __enter__(self) -> "BagWriter":
    return self

  def __exit__(self, *exc) -> None:
    self.close()

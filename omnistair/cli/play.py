"""`omnistair play`: a recorded bag's clouds and odometry on DDS as the ROS 2 topics, paced by the bag's clock.

What goes out (the topics ``deploy run`` and ``map serve`` read, :mod:`omnistair.dds.wire_topics`):

* the cloud topic as recorded: ``sensor_msgs/PointCloud2`` (DDS type ``PointCloud2_``) or Livox
  ``livox_ros_driver2/CustomMsg`` (``CustomMsg_``); the odometry topic as ``nav_msgs/Odometry`` (``Odometry_``);
  each on ``rt/<bag topic>`` (``--cloud-topic`` / ``--odom-topic`` name the bag's topics);
* a ROS 2 bag's little-endian CDR sample of one of these three types is published byte for byte as recorded;
  anything else is re-encoded (counted per topic in ``reencoded``): a ROS 1 message (PointCloud2 and Odometry
  rebuilt field by field, a CustomMsg with its points, per-point times and reflectivity), a big-endian sample,
  and a ``PoseStamped`` / ``PoseWithCovarianceStamped`` pose, published as an Odometry of that pose (child frame
  ``pelvis``, zero twist and covariances);
* header stamps are the bag's (the map server and the controller pair clouds with odometry by them); with
  ``--restamp`` every stamp (and a CustomMsg's ``timebase``) is shifted by one offset, from the bag's first
  receive time to the wall clock when playing starts, so that the stream reads as live;
* messages are sent at their receive (bag) times divided by ``--rate``, on reliable writers (a cloud stays
  resendable for its writer's history), after waiting up to ``--wait`` s for a subscriber on each topic.

A message that does not decode (re-encoded topics) or a damaged part of the bag is counted and skipped.
"""

from __future__ import annotations

import struct
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from omnistair.cli.dds_flags import dds_cfg, open_node, stop_on_sigterm, topic_name
from omnistair.cli.flags import JsonFlag, check_positive
from omnistair.cli.output import finish_run
from omnistair.io.topics import CLOUD_TOPIC, ODOM_TOPIC

NS = 1_000_000_000
ODOMETRY = "nav_msgs/msg/Odometry"
POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
CLOUD_DEPTH = 10
"""History of the cloud writer (as deploy bridge's: a cloud stays resendable for 1 s of newer frames at 10 Hz)."""
ODOM_DEPTH = 100
"""History of the odometry writer."""


@dataclass
class Stream:
  """One played topic: where it goes and what went."""

  topic: str  # in the bag
  dds_topic: str
  msgtype: str  # in the bag
  encoding: str
  idl: type
  kind: str  # 'cloud' or 'odom'
  writer: object = None
  published: int = 0
  reencoded: int = 0
  bad: int = 0
  bad_message: str = ""
  stamps: list = field(default_factory=lambda: [None, None])

  def summary(self, matched: int) -> dict:
    d = {"dds_topic": self.dds_topic, "msgtype": self.msgtype, "encoding": self.encoding,
         "dds_type": self.idl.__idl__.idl_transformed_typename, "published": self.published,
         "reencoded": self.reencoded, "bad_messages": self.bad, "stamps": self.stamps, "subscribers": matched}
    if self.bad_message:
      d["bad_message"] = self.bad_message
    return d


def _ros2_object(msg, store):
  """A ROS 1 message object rebuilt with the ROS 2 type store's classes (``std_msgs/Header`` loses seq)."""
  import dataclasses

  if not dataclasses.is_dataclass(msg):
    return [_ros2_object(m, store) for m in msg] if isinstance(msg, list) else msg
  cls = store.types[msg.__msgtype__]
  return cls(**{f.name: _ros2_object(getattr(msg, f.name), store) for f in dataclasses.fields(msg)
                if f.name not in ("__msgtype__", "seq" if msg.__msgtype__ == "std_msgs/msg/Header" else "")})


def ros2_sample(raw: bytes, msgtype: str, encoding: str) -> tuple[bytes, bool]:
  """(little-endian CDR sample of ``raw`` as published, re-encoded?): a ROS 2 LE sample of PointCloud2,
  CustomMsg or Odometry as is; a pose of another type as an Odometry; ROS 1 and big-endian samples rebuilt."""
  from omnistair.io import livox
  from omnistair.io.messages import encode_odometry
  from omnistair.io.ros2 import decode_pose, typestore

  if encoding == "cdr" and len(raw) >= 4 and raw[:2] == b"\x00\x01" and msgtype in (POINTCLOUD2, livox.MSGTYPE,
                                                                                    ODOMETRY):
    return raw, False
  if msgtype == livox.MSGTYPE:
    c = livox.decode_ros1(raw) if encoding == "ros1" else livox.decode_cdr(raw)
    return livox.encode_cdr(c.t, c.frame_id, c.points, c.offset_time, c.timebase, c.reflectivity, c.lidar_id), True
  if msgtype in (POINTCLOUD2, ODOMETRY):
    store = typestore()
    msg = (_ros2_object(typestore("ros1").deserialize_ros1(raw, msgtype), store) if encoding == "ros1"
           else store.deserialize_cdr(raw, msgtype))
    return bytes(store.serialize_cdr(msg, msgtype)), True
  ev = decode_pose(raw, msgtype, encoding)
  return encode_odometry(ev.t, ev.pos, ev.quat, ev.frame_id or "odom"), True


def shift_stamps(sample: bytes, shift_ns: int, livox: bool = False) -> bytes:
  """A little-endian CDR sample whose header stamp (the body's first field) is ``shift_ns`` later; for a Livox
  CustomMsg its ``timebase`` too. ValueError when the stamp leaves the int32 seconds of a ROS time."""
  from omnistair.io.cdr import CdrReader

  b = bytearray(sample)
  sec, nsec = struct.unpack_from("<iI", b, 4)
  new_sec, new_nsec = divmod(sec * NS + nsec + shift_ns, NS)
  if not -(1 << 31) <= new_sec < (1 << 31):
    raise ValueError(f"stamp {sec}.{nsec:09d} shifted by {shift_ns} ns does not fit a ROS time")
  struct.pack_into("<iI", b, 4, new_sec, new_nsec)
  if livox:
    r = CdrReader.of_sample(b)
    r.stamp()
    r.string("replace")
    r.align(8)
    (timebase,) = struct.unpack_from("<Q", b, r.pos)
    struct.pack_into("<Q", b, r.pos, max(0, timebase + shift_ns))
  return bytes(b)


def _stamp_s(sample: bytes) -> float:
  sec, nsec = struct.unpack_from("<iI", sample, 4)
  return sec + nsec * 1e-9


def _writer(node, name: str, idl: type, depth: int):
  """A reliable keep-last ``depth`` writer on ``node`` (a sample stays resendable until ``depth`` newer ones)."""
  from cyclonedds.core import Policy, Qos
  from cyclonedds.pub import DataWriter
  from cyclonedds.util import duration

  qos = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(depth))
  return DataWriter(node.dp, node.topic(name, idl), qos=qos)


def _wait_for_subscribers(streams: list[Stream], wait_s: float, stop) -> None:
  from omnistair.dds.transport import matched_readers

  t_end = time.monotonic() + wait_s
  while not stop.is_set() and time.monotonic() < t_end:
    if all(matched_readers(s.writer) > 0 for s in streams):
      return
    stop.wait(0.02)


def play_bag(bag_path: Path, streams: dict[str, Stream], node, rate: float = 1.0, seconds: float | None = None,
             restamp: bool = False, wait_s: float = 5.0, stop=None) -> dict:
  """Publish the bag's messages on ``streams`` (by bag topic) through ``node``; the summary of :func:`play`."""
  import threading

  from omnistair.dds.transport import matched_readers, write_raw
  from omnistair.io import livox
  from omnistair.io.ros2 import _serde_errors, open_bag

  stop = threading.Event() if stop is None else stop
  for s in streams.values():
    s.writer = _writer(node, s.dds_topic, s.idl, CLOUD_DEPTH if s.kind == "cloud" else ODOM_DEPTH)
  _wait_for_subscribers(list(streams.values()), wait_s, stop)
  matched = {t: matched_readers(s.writer) for t, s in streams.items()}
  for t, n in matched.items():
    if not n:
      print(f"play: no subscriber on {streams[t].dds_topic} after {wait_s:g} s; playing anyway", file=sys.stderr)
  stats: dict = {}
  errors = _serde_errors()
  t0_ns = shift_ns = None
  wall0 = time.monotonic()
  late_max = 0.0
  last_ns = None
  interrupted = False
  with open_bag(bag_path, stats) as bag:
    for topic, recv_ns, raw in bag.messages(list(streams)):
      if stop.is_set():
        interrupted = True
        break
      s = streams[topic]
      if t0_ns is None:
        t0_ns, wall0 = recv_ns, time.monotonic()
        shift_ns = time.time_ns() - recv_ns if restamp else 0
      if seconds is not None and recv_ns - t0_ns > seconds * NS:
        break
      try:
        sample, reencoded = ros2_sample(bytes(raw), s.msgtype, s.encoding)
        if restamp:
          sample = shift_stamps(sample, shift_ns, livox=s.msgtype == livox.MSGTYPE)
        stamp = _stamp_s(sample)
      except (*errors, struct.error) as e:
        s.bad += 1
        s.bad_message = f"{type(e).__name__}: {e}"[:300]
        continue
      delay = wall0 + (recv_ns - t0_ns) / NS / rate - time.monotonic()
      if delay > 0 and stop.wait(delay):
        interrupted = True
        break
      late_max = max(late_max, -delay)
      write_raw(s.writer, sample)
      s.published += 1
      s.reencoded += reencoded
      s.stamps = [stamp if s.stamps[0] is None else s.stamps[0], stamp]
      last_ns = recv_ns
  wall = time.monotonic() - wall0
  from cyclonedds.util import duration

  for s in streams.values():  # let reliable readers have what they still miss
    s.writer.wait_for_acks(duration(seconds=2))
  doc = {"bag": str(bag_path), "storage": bag.kind, "rate": rate, "restamped": restamp,
         "restamp_offset_s": shift_ns / NS if restamp and shift_ns is not None else 0.0,
         "played_bag_s": 0.0 if last_ns is None else (last_ns - t0_ns) / NS, "wall_s": wall,
         "late_max_ms": late_max * 1e3, "interrupted": interrupted,
         "topics": {t: s.summary(matched[t]) for t, s in streams.items()},
         "storage_errors": stats.get("storage_errors", 0)}
  for key in ("storage_error", "truncated", "metadata"):
    if key in stats:
      doc[key] = stats[key]
  return doc


def streams_of(bag_path: Path, cloud_topic: str, odom_topic: str) -> dict[str, Stream]:
  """The two streams of a bag, its topics checked (:class:`omnistair.io.storage_base.BagError` naming the bag's
  topics when one is missing or of another type)."""
  from omnistair.dds.ros2_msgs import CustomMsg_, Odometry_, PointCloud2_
  from omnistair.io import livox
  from omnistair.io.ros2 import CLOUD_TYPES, POSE_TYPES, check_topics, open_bag

  with open_bag(bag_path) as bag:
    infos = check_topics(bag, {cloud_topic: (CLOUD_TYPES, "cloud"), odom_topic: (POSE_TYPES, "pose")})
  c, o = infos[cloud_topic], infos[odom_topic]
  return {cloud_topic: Stream(cloud_topic, topic_name("--cloud-topic", cloud_topic), c.msgtype, c.encoding,
                              CustomMsg_ if c.msgtype == livox.MSGTYPE else PointCloud2_, "cloud"),
          odom_topic: Stream(odom_topic, topic_name("--odom-topic", odom_topic), o.msgtype, o.encoding, Odometry_,
                             "odom")}


def play(bag: Path, rate: float = 1.0, seconds: float | None = None, domain_id: int = 0, interface: str = "lo",
         cloud_topic: str = CLOUD_TOPIC, odom_topic: str = ODOM_TOPIC, restamp: bool = False, wait: float = 5.0,
         json_out: JsonFlag = False) -> int:
  """Publish a bag's clouds and odometry on DDS as the ROS 2 topics (rt/...), paced by the bag's receive times,
  for `map serve` and `deploy run` to read as they read the robot's.

  Clouds go out as recorded (PointCloud2 or Livox CustomMsg), poses as nav_msgs/Odometry; a ROS 2 bag's samples
  of these types byte for byte, with the bag's header stamps unless --restamp.

  Args:
    bag: the bag (a ROS 2 folder, .db3 or .mcap file, or a ROS 1 .bag), e.g. of `omnistair record`.
    rate: playback speed factor (2: twice as fast as recorded).
    seconds: play only the first this many seconds of the bag (bag time; default: all of it).
    domain_id: DDS domain (the real robot's network: 0).
    interface: network interface DDS binds to (lo: loopback only, unicast discovery).
    cloud_topic: the bag's cloud topic (PointCloud2 or CustomMsg), published as rt/<topic>.
    odom_topic: the bag's pose topic (Odometry, PoseStamped or PoseWithCovarianceStamped), published as an
      Odometry on rt/<topic>.
    restamp: shift every header stamp by one offset so that the first message reads as sent now (default: the
      bag's stamps, which the map server pairs clouds and odometry by).
    wait: seconds to wait for a subscriber on each topic before playing (0: start at once).
  """
  check_positive("--rate", rate)
  check_positive("--seconds", seconds)
  check_positive("--wait", wait, strict=False)
  dds = dds_cfg(domain_id, interface)
  streams = streams_of(bag, cloud_topic, odom_topic)  # a missing bag or topic fails before DDS starts
  node = open_node(dds)
  names = ", ".join(f"{s.dds_topic} ({s.msgtype.rsplit('/', 1)[-1]})" for s in streams.values())
  print(f"play: {bag} on DDS domain {domain_id} ({interface}): {names}, rate {rate:g}", file=sys.stderr)
  try:
    doc = play_bag(bag, streams, node, rate=rate, seconds=seconds, restamp=restamp, wait_s=wait,
                   stop=stop_on_sigterm())
  finally:
    node.close()
  doc["domain_id"], doc["interface"] = domain_id, interface
  return finish_run(doc, json_out, _print_play, interrupted=doc["interrupted"])


def _print_play(doc: dict) -> None:
  for t, s in doc["topics"].items():
    span = s["stamps"]
    when = "" if span[0] is None else f", stamps {span[0]:.3f} .. {span[1]:.3f} s"
    print(f"{t} -> {s['dds_topic']}: {s['published']} published ({s['reencoded']} re-encoded, "
          f"{s['bad_messages']} bad){when}; {s['subscribers']} subscriber(s)")
  print(f"{doc['played_bag_s']:.2f} s of bag time in {doc['wall_s']:.2f} s (rate {doc['rate']:g}, latest send "
        f"{doc['late_max_ms']:.1f} ms behind)" + ("; interrupted" if doc["interrupted"] else ""))

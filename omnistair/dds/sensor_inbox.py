"""The Mid-360 clouds and the odometry off the wire, decoded with numpy and kept for a loop: the receive thread
that ``deploy run`` (:class:`omnistair.dds.inbox.Inbox`, which adds the robot's state and remote) and
``map serve`` (:mod:`omnistair.dds.map_server`) share.

The odometry is decoded (malformed samples counted); the clouds are refused when oversized (before their
points are read), cleaned of non-finite points (both counted), and kept two deep (older ones counted as
``clouds_backlog_dropped``), each with its publication time (the sample's source timestamp) and its arrival
time (the wall clock when it was taken), looked up by stamp (:meth:`SensorInbox.published_at`,
:meth:`SensorInbox.arrived_at`). Nothing raised while decoding ends the thread: it is counted (``errors``).
"""

from __future__ import annotations

import collections
import threading
import time

import numpy as np

from omnistair.dds.background import BackgroundLoop
from omnistair.dds.ros2_msgs import CloudTooLarge, Odometry_, decode_custommsg, decode_odometry, decode_pointcloud2
from omnistair.dds.transport import Node, take_raw
from omnistair.dds.wire_topics import WireTopics
from omnistair.deploy.messages import OdometrySample

CLOUD_READER_DEPTH = 16
"""History of the cloud reader. A reliable reader gets a writer's samples in order: those that arrive while an
earlier one is still missing fragments (a large cloud being resent) wait behind it and come out together; a
shorter history would drop the oldest of such a burst before they are taken, uncounted. All are taken and
decoded (each is counted); the inbox keeps the newest two and counts the others as ``clouds_backlog_dropped``."""
SENSOR_COUNTERS = ("odometry", "odometry_malformed", "clouds", "clouds_oversize", "clouds_malformed", "clouds_empty",
                   "cloud_points_nonfinite", "clouds_backlog_dropped")
"""What the inbox counts of the odometry and the clouds (then ``errors``: exceptions of the thread's body)."""
CLOUD_TIMES_KEPT = 64
"""Clouds whose publication and arrival times are kept (6 s of a 10 Hz lidar)."""


def _stamp_key(t: float) -> float:
  return round(t, 6)


class SensorInbox(BackgroundLoop):
  """The receive thread of the clouds and the odometry (:meth:`poll` its body, :meth:`drain_sensors` what it kept)."""

  thread_name = "dds-sensors"
  LEADING_COUNTERS: tuple[str, ...] = ()
  """Counters a subclass puts before :data:`SENSOR_COUNTERS` in :attr:`stats`."""

  def __init__(self, node: Node, topics: WireTopics, max_cloud_points: int):
    super().__init__()
    self.node = node
    self.max_cloud_points = int(max_cloud_points)
    self.cloud_type = topics.cloud_type
    self.r_odom = node.reader(topics.odom, Odometry_, depth=64)
    self.r_cloud = node.reader(topics.cloud, topics.cloud_idl, depth=CLOUD_READER_DEPTH,
                               reliable=topics.cloud_reliable)
    self._lock = threading.Lock()
    self.odometry: collections.deque = collections.deque(maxlen=256)
    self.clouds: collections.deque = collections.deque(maxlen=2)
    self.cloud_sources: collections.OrderedDict = collections.OrderedDict()  # stamp -> publication time (s)
    self.cloud_arrivals: collections.OrderedDict = collections.OrderedDict()  # stamp -> arrival time (s)
    self.stats = {k: 0 for k in self.LEADING_COUNTERS + SENSOR_COUNTERS + ("errors",)}
    self.last_error: str | None = None
    self.odom_frame_id: str | None = None
    """The ``header.frame_id`` of the newest odometry sample (the odometry frame)."""
    self.odom_arrived: float | None = None
    """When the newest odometry sample was taken off the wire (wall clock, s)."""

  def _run(self) -> None:
    while not self._stop.is_set():
      self.node.wait(0.05)
      try:
        self.poll()
      except Exception as e:  # never lose the thread: counted, the loop's staleness checks take over
        self.stats["errors"] += 1
        self.last_error = f"{type(e).__name__}: {e}"

  def poll(self) -> None:
    """Take and decode everything pending (the thread's body; callable directly in tests)."""
    self.poll_sensors()

  def poll_sensors(self) -> None:
    """Take and decode the pending odometry and clouds."""
    s = self.stats
    for raw, _ in take_raw(self.r_odom, 64):
      try:
        o = decode_odometry(raw)
      except ValueError:
        s["odometry_malformed"] += 1
        continue
      s["odometry"] += 1
      self.odom_frame_id = o.frame_id
      self.odom_arrived = time.time()
      self.odometry.append(OdometrySample(o.t, o.pos, o.quat))
    for raw, src_ns in take_raw(self.r_cloud, CLOUD_READER_DEPTH):
      arrived = time.time()
      s["clouds"] += 1
      try:
        c = (decode_pointcloud2 if self.cloud_type == "pointcloud2" else decode_custommsg)(raw, self.max_cloud_points)
      except CloudTooLarge:
        s["clouds_oversize"] += 1
        continue
      except (ValueError, UnicodeDecodeError):
        s["clouds_malformed"] += 1
        continue
      pts = c.points
      ok = np.isfinite(pts).all(axis=1)
      bad = int(pts.shape[0] - np.count_nonzero(ok))
      if bad:
        s["cloud_points_nonfinite"] += bad
        pts = pts[ok]
      if pts.shape[0] == 0:
        s["clouds_empty"] += 1
        continue
      with self._lock:
        if len(self.clouds) == self.clouds.maxlen:
          s["clouds_backlog_dropped"] += 1
        self.clouds.append((c.t, pts))
        key = _stamp_key(c.t)
        self.cloud_sources[key] = src_ns * 1e-9
        self.cloud_arrivals[key] = arrived
        while len(self.cloud_sources) > CLOUD_TIMES_KEPT:
          self.cloud_sources.popitem(last=False)
        while len(self.cloud_arrivals) > CLOUD_TIMES_KEPT:
          self.cloud_arrivals.popitem(last=False)

  def drain_sensors(self) -> tuple[list[OdometrySample], list[tuple[float, np.ndarray]]]:
    """(odometry samples, (stamp, points) clouds) received since the last drain; call with :attr:`_lock` held or
    through :meth:`drain`."""
    odom = [self.odometry.popleft() for _ in range(len(self.odometry))]
    clouds = list(self.clouds)
    self.clouds.clear()
    return odom, clouds

  def drain(self):
    """(odometry samples, clouds) received since the last drain."""
    with self._lock:
      return self.drain_sensors()

  def published_at(self, stamp: float) -> float | None:
    """When the cloud stamped ``stamp`` was published (its source timestamp, s), if it is still kept."""
    with self._lock:
      return self.cloud_sources.get(_stamp_key(stamp))

  def arrived_at(self, stamp: float) -> float | None:
    """When the cloud stamped ``stamp`` was taken off the wire (wall clock, s), if it is still kept."""
    with self._lock:
      return self.cloud_arrivals.get(_stamp_key(stamp))

"""The receive thread of the controller on the wire: what the DDS readers get, decoded with numpy and kept
for the control loop.

``rt/lowstate`` is CRC checked (bad ones dropped and counted; its ``mode_machine`` goes to the command
writer), the odometry decoded, the clouds refused when oversized (before their points are read) and
cleaned of non-finite points (both counted), the remote's keys (their rising edges) and sticks kept.
Nothing raised while decoding ends the thread: it is counted, and the loop's staleness checks take over.
"""

from __future__ import annotations

import collections
import threading
import time

import numpy as np

from omnistair.dds.background import BackgroundLoop
from omnistair.dds.command_writer import CommandWriter
from omnistair.dds.remote import RemoteKeys, decode_remote
from omnistair.dds.ros2_msgs import CloudTooLarge, Odometry_, decode_custommsg, decode_odometry, decode_pointcloud2
from omnistair.dds.transport import Node, take_raw
from omnistair.dds.unitree_hg import LowState_, decode_lowstate
from omnistair.dds.wire_topics import WireTopics
from omnistair.deploy.messages import OdometrySample


class Inbox(BackgroundLoop):
  """The receive thread: decodes what the readers get and keeps it for the control loop."""

  thread_name = "dds-inbox"

  def __init__(self, node: Node, topics: WireTopics, writer: CommandWriter | None, max_cloud_points: int):
    super().__init__()
    self.node = node
    self.writer = writer
    self.max_cloud_points = int(max_cloud_points)
    self.cloud_type = topics.cloud_type
    self.r_state = node.reader(topics.lowstate, LowState_, depth=8)
    self.r_odom = node.reader(topics.odom, Odometry_, depth=64)
    self.r_cloud = node.reader(topics.cloud, topics.cloud_idl, depth=2, reliable=topics.cloud_reliable)
    self._lock = threading.Lock()
    self.state: tuple[float, object] | None = None  # (receive time, LowStateFrame)
    self.odometry: collections.deque = collections.deque(maxlen=256)
    self.clouds: collections.deque = collections.deque(maxlen=2)
    self.cloud_sources: collections.OrderedDict = collections.OrderedDict()  # stamp -> publication time (s)
    self.keys = RemoteKeys()
    self.key_edges: set[str] = set()
    self.sticks = (0.0, 0.0, 0.0, 0.0)
    self.stats = {"states": 0, "states_bad_crc": 0, "states_malformed": 0, "odometry": 0, "odometry_malformed": 0,
                  "clouds": 0, "clouds_oversize": 0, "clouds_malformed": 0, "clouds_empty": 0,
                  "cloud_points_nonfinite": 0, "clouds_backlog_dropped": 0, "errors": 0}
    self.last_error: str | None = None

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
    s = self.stats
    for raw, _ in take_raw(self.r_state, 8):
      now = time.time()
      try:
        f = decode_lowstate(raw)
      except ValueError:
        s["states_malformed"] += 1
        continue
      if not f.crc_ok:
        s["states_bad_crc"] += 1
        continue
      s["states"] += 1
      if self.writer is not None:
        self.writer.set_mode_machine(f.mode_machine)
      try:
        r = decode_remote(f.wireless_remote)
      except ValueError:
        r = None
      with self._lock:
        self.state = (now, f)
        if r is not None:
          self.key_edges |= self.keys.update(r)
          self.sticks = (r.lx, r.ly, r.rx, r.ry)
    for raw, _ in take_raw(self.r_odom, 64):
      try:
        o = decode_odometry(raw)
      except ValueError:
        s["odometry_malformed"] += 1
        continue
      s["odometry"] += 1
      self.odometry.append(OdometrySample(o.t, o.pos, o.quat))
    for raw, src_ns in take_raw(self.r_cloud, 2):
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
        self.cloud_sources[round(c.t, 6)] = src_ns * 1e-9
        while len(self.cloud_sources) > 64:
          self.cloud_sources.popitem(last=False)

  def drain(self):
    """(state, odometry samples, clouds, key edges, sticks) received since the last drain."""
    with self._lock:
      state = self.state
      odom = [self.odometry.popleft() for _ in range(len(self.odometry))]
      clouds = list(self.clouds)
      self.clouds.clear()
      edges, self.key_edges = self.key_edges, set()
      return state, odom, clouds, edges, self.sticks

  def published_at(self, stamp: float) -> float | None:
    with self._lock:
      return self.cloud_sources.get(round(stamp, 6))

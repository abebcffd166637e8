"""The receive thread of the controller on the wire: what the DDS readers get, decoded with numpy and kept
for the control loop.

``rt/lowstate`` is CRC checked (bad ones dropped and counted; its ``mode_machine`` goes to the command
writer), the remote's keys (their rising edges) and sticks kept; the odometry and the clouds are read as
``map serve`` reads them (:class:`omnistair.dds.sensor_inbox.SensorInbox`: the odometry decoded, the clouds
refused when oversized (before their points are read) and cleaned of non-finite points, both counted).
Nothing raised while decoding ends the thread: it is counted, and the loop's staleness checks take over.
"""

from __future__ import annotations

import time

from omnistair.dds.command_writer import CommandWriter
from omnistair.dds.remote import RemoteKeys, decode_remote
from omnistair.dds.sensor_inbox import CLOUD_READER_DEPTH, SensorInbox
from omnistair.dds.transport import Node, take_raw
from omnistair.dds.unitree_hg import LowState_, decode_lowstate
from omnistair.dds.wire_topics import WireTopics

__all__ = ["CLOUD_READER_DEPTH", "Inbox"]


class Inbox(SensorInbox):
  """The receive thread: decodes what the readers get and keeps it for the control loop."""

  thread_name = "dds-inbox"
  LEADING_COUNTERS = ("states", "states_bad_crc", "states_malformed")

  def __init__(self, node: Node, topics: WireTopics, writer: CommandWriter | None, max_cloud_points: int):
    self.r_state = node.reader(topics.lowstate, LowState_, depth=8)
    super().__init__(node, topics, max_cloud_points)
    self.writer = writer
    self.state: tuple[float, object] | None = None  # (receive time, LowStateFrame)
    self.keys = RemoteKeys()
    self.key_edges: set[str] = set()
    self.sticks = (0.0, 0.0, 0.0, 0.0)

  def poll(self) -> None:
    """Take and decode everything pending (the thread's body; callable directly in tests)."""
    self.poll_state()
    self.poll_sensors()

  def poll_state(self) -> None:
    """Take and decode the pending robot states (and the remote in them)."""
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

  def drain(self):
    """(state, odometry samples, clouds, key edges, sticks) received since the last drain."""
    with self._lock:
      odom, clouds = self.drain_sensors()
      edges, self.key_edges = self.key_edges, set()
      return self.state, odom, clouds, edges, self.sticks

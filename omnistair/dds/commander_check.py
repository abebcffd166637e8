"""One commander of the G1's motors: another ``rt/lowcmd`` publisher refused before the first command."""

from __future__ import annotations

import time

from omnistair.dds.transport import Node, matched_writers
from omnistair.dds.unitree_hg import LowCmd_
from omnistair.errors import UserError
from omnistair.io.topics import LOWCMD_TOPIC


class AnotherCommander(UserError):
  """Another process publishes ``rt/lowcmd``: two commanders would fight over the motors."""


def check_no_other_commander(node: Node, topic: str = LOWCMD_TOPIC, discovery_s: float = 1.0, reader=None):
  """Listen ``discovery_s`` on ``topic``; :class:`AnotherCommander` when another writer is there. Returns the
  reader (kept by the loop to watch for one appearing later)."""
  r = reader if reader is not None else node.reader(topic, LowCmd_, depth=1, wait=False)
  deadline = time.time() + discovery_s
  while True:
    n = matched_writers(r)
    if n:
      raise AnotherCommander(
        f"{n} other publisher(s) of {topic} on DDS domain {node.cfg.domain_id} ({node.cfg.interface}): stop the "
        "other controller (or the robot's built-in motion control) first")
    if time.time() >= deadline:
      return r
    time.sleep(0.02)

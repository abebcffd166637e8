"""The DDS flags the commands on the wire share (``deploy run``, ``deploy bridge``, ``map serve``, ``play``):
domain and interface, the participant, topic names, and SIGTERM as a clean stop."""

from __future__ import annotations

import signal
import threading

from omnistair.errors import UsageError


def dds_cfg(domain_id: int, interface: str):
  """The DDS settings of ``--domain-id`` / ``--interface``; a bad one is a UsageError naming the flag."""
  from omnistair.dds.transport import MAX_DOMAIN_ID, DdsCfg, DdsError, config_xml

  if not 0 <= domain_id <= MAX_DOMAIN_ID:
    raise UsageError(f"--domain-id must be in 0..{MAX_DOMAIN_ID}, got {domain_id}")
  try:
    config_xml(interface)
  except DdsError as e:
    raise UsageError(f"--interface: {e}") from e
  return DdsCfg(domain_id, interface)


def open_node(cfg):
  """A DDS participant; a failure to open one (no such interface, ...) is one line."""
  from omnistair.dds.transport import DdsError, Node
  from omnistair.errors import UserError

  try:
    return Node(cfg)
  except DdsError as e:
    raise UserError(str(e)) from e


def stop_on_sigterm() -> threading.Event:
  """An event set by SIGTERM (a service manager stopping the command), so a loop can end cleanly."""
  stop = threading.Event()
  try:
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
  except ValueError:  # not the main thread (tests calling the function)
    pass
  return stop


def topic_name(flag: str, name: str) -> str:
  """The DDS topic (``rt/...``) of a ROS 2 topic name given to ``flag``."""
  from omnistair.dds.ros2_msgs import ros_topic

  if not name or any(c.isspace() for c in name):
    raise UsageError(f"{flag} must be a topic name, got {name!r}")
  return ros_topic(name)

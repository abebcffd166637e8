"""The robot's topics on the wire, as the controller (``deploy run``) reads them and the simulated G1
(``deploy bridge``) writes them: the G1's ``rt/lowstate`` / ``rt/lowcmd`` and the ROS 2 nodes' clouds and
odometry, their defaults those of :mod:`omnistair.io.topics`."""

from __future__ import annotations

from dataclasses import dataclass

from omnistair.dds.ros2_msgs import CustomMsg_, PointCloud2_, ros_topic
from omnistair.io.topics import CLOUD_TOPIC, LOWCMD_TOPIC, LOWSTATE_TOPIC, ODOM_TOPIC

CLOUD_TYPES = ("pointcloud2", "livox")
"""'pointcloud2' (sensor_msgs/PointCloud2) or 'livox' (livox_ros_driver2/CustomMsg)."""


@dataclass(frozen=True)
class WireTopics:
  lowstate: str = LOWSTATE_TOPIC
  lowcmd: str = LOWCMD_TOPIC
  cloud: str = ros_topic(CLOUD_TOPIC)
  cloud_type: str = "pointcloud2"
  """One of :data:`CLOUD_TYPES`."""
  odom: str = ros_topic(ODOM_TOPIC)
  cloud_reliable: bool = True
  """The controller reads the clouds reliably (lost fragments resent; matches the ROS 2 default QoS of
  livox_ros_driver2); False for a driver publishing best effort (sensor-data QoS)."""

  def __post_init__(self):
    if self.cloud_type not in CLOUD_TYPES:
      raise ValueError(f"cloud type must be one of {CLOUD_TYPES}, got {self.cloud_type!r}")

  @property
  def cloud_idl(self) -> type:
    """The IDL type of the clouds."""
    return PointCloud2_ if self.cloud_type == "pointcloud2" else CustomMsg_

  def summary(self) -> dict:
    """The topics as the JSON of both commands lists them (with the DDS domain's id and interface)."""
    return {"lowstate": self.lowstate, "lowcmd": self.lowcmd, "cloud": self.cloud, "cloud_type": self.cloud_type,
            "odom": self.odom}

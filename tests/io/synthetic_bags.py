"""Small bags for the io tests: a G1 standing still over a flat floor, seen by its Mid-360, written with
omnistair's BagWriter in any storage (sqlite3, mcap, ROS 1) and cloud type (PointCloud2, Livox CustomMsg)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from omnistair.io import livox
from omnistair.io.ros2 import BagWriter, pose_to_odometry, xyz_to_pointcloud2

CLOUD = "/livox/lidar"
ODOM = "/dlio/odom_node/odom"
BASE = np.array([0.0, 0.0, 0.78])
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


@lru_cache(maxsize=1)
def extrinsic() -> tuple[np.ndarray, np.ndarray]:
  from omnistair.io.extrinsic import g1_mid360

  return g1_mid360().as_tuple()


def floor_points_sensor(n: int = 3000, seed: int = 0, half: float = 1.4) -> np.ndarray:
  """Points of the floor z = 0 around the robot, [n, 3] float32 in the Mid-360 frame."""
  p_bs, r_bs = extrinsic()
  xy = np.random.default_rng(seed).uniform(-half, half, (n, 2))
  world = np.column_stack([xy, np.zeros(n)])
  return ((world - (BASE + p_bs)) @ r_bs).astype(np.float32)  # p_s = R^T (p_w - s)


def write_bag(path: Path, storage: str = "sqlite3", cloud_type: str = "pc2", seconds: float = 1.0,
              odom_hz: float = 50.0, cloud_hz: float = 10.0, cloud_start: float = 0.3, cloud_offset: float = 0.0,
              odom_poses=None, points: int = 3000, cloud_frame: str = "mid360", cloud_points=None,
              livox_span: float = 0.0) -> Path:
  """A bag of ``seconds`` of odometry (from t = 0) and clouds (from ``cloud_start``, stamped
  ``cloud_offset`` s off the odometry clock); ``odom_poses(k, t) -> (pos, quat)`` overrides the pose of
  odometry message k; ``cloud_points(k) -> [N, 3]`` the points of cloud k; Livox points' offset_time spans
  ``livox_span`` s (0: all measured at the stamp). Returns the bag's path."""
  topics = {CLOUD: "sensor_msgs/msg/PointCloud2" if cloud_type == "pc2" else livox.MSGTYPE,
            ODOM: "nav_msgs/msg/Odometry"}
  pts = floor_points_sensor(points)
  n_odom = int(round(seconds * odom_hz))
  clouds = [cloud_start + k / cloud_hz for k in range(int(round((seconds - cloud_start) * cloud_hz)))]
  events = [(k / odom_hz, "odom", k) for k in range(n_odom)] + [(t, "cloud", k) for k, t in enumerate(clouds)]
  with BagWriter(path, topics, storage=storage) as bag:
    for t, kind, k in sorted(events):
      if kind == "odom":
        pos, quat = (BASE, IDENTITY) if odom_poses is None else odom_poses(k, t)
        bag.write(ODOM, pose_to_odometry(t, pos, quat), t)
        continue
      cloud = pts if cloud_points is None else cloud_points(k)
      stamp = t + cloud_offset
      if cloud_type == "pc2":
        msg = xyz_to_pointcloud2(cloud, stamp, cloud_frame)
      else:
        offsets = np.linspace(0, livox_span * 1e9, len(cloud)).astype(np.uint32)
        msg = livox.encode_cdr(stamp, cloud_frame, cloud, offsets)
      bag.write(CLOUD, msg, t)
  return path


def storage_file(bag: Path) -> Path:
  """The one storage file of a bag (the .db3 / .mcap in a ROS 2 folder, the .bag itself)."""
  if bag.is_file():
    return bag
  (f,) = [p for p in bag.iterdir() if p.suffix in (".db3", ".mcap")]
  return f

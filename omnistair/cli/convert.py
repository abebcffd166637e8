"""`omnistair convert`: point files (.npy / .pcd / .ply) with poses -> a ROS 2 bag that `omnistair replay` reads."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Literal

import numpy as np

from omnistair.cli.flags import JsonFlag
from omnistair.cli.output import print_json
from omnistair.errors import InputFileError, UsageError

from omnistair.io.topics import CLOUD_TOPIC, ODOM_TOPIC


def convert(clouds: tuple[Path, ...], out: Path, poses: Path | None = None, stamps: Path | None = None,
            rate: float = 10.0, start: float = 0.0,
            pose: tuple[float, float, float, float, float, float, float] | None = None, repeat: int = 1,
            odom_rate: float = 50.0, points_frame: Literal["sensor", "odom"] = "sensor", frame_id: str | None = None,
            cloud_type: Literal["pointcloud2", "livox"] = "pointcloud2",
            storage: Literal["sqlite3", "mcap"] = "sqlite3", cloud_topic: str = CLOUD_TOPIC,
            odom_topic: str = ODOM_TOPIC, json_out: JsonFlag = False) -> int:
  """Write point files and the robot's poses as a ROS 2 bag: one cloud per file, odometry of the base.

  Clouds are stamped by --stamps, else by the poses file row for row when it has one pose per cloud,
  else at --rate from the first pose's time (or --start). Odometry (nav_msgs/Odometry of the base,
  frame 'odom', child 'pelvis') is written at --odom-rate, interpolated between the given poses (linear
  position, slerp orientation), over the poses' span; with --pose, a robot standing still. Replay the
  bag with `omnistair replay --cloud-frame sensor` (points in the lidar frame; --extrinsic places it on
  the robot) or `--cloud-frame odom` (points already in the odometry frame).

  Args:
    clouds: point files and folders of them (.npy [N, >=3] or with fields x, y, z; .pcd ascii, binary or
      binary_compressed; .ply ascii or binary), taken in natural name order (frame_2 before frame_10).
    out: bag folder to create (must not exist).
    poses: TUM trajectory of the base in the odometry frame: lines 't x y z qx qy qz qw' (s, m; w last).
    stamps: text file with one cloud stamp per line (s).
    rate: cloud rate (Hz) when neither --stamps nor one pose per cloud gives the stamps.
    start: first cloud stamp (s) without poses or stamps.
    pose: x y z qw qx qy qz of a base standing still, instead of --poses.
    repeat: write each cloud this many times, one after the other (a single scan as a stream).
    odom_rate: odometry rate (Hz); 0 writes the given poses only.
    points_frame: 'sensor' (points in the lidar frame) or 'odom' (in the odometry frame).
    frame_id: header.frame_id of the clouds (default 'mid360' for sensor, 'odom' for odom).
    cloud_type: 'pointcloud2' (sensor_msgs/PointCloud2, x y z float32) or 'livox'
      (livox_ros_driver2/CustomMsg, offset_time 0).
    storage: 'sqlite3' or 'mcap'.
    cloud_topic: topic of the clouds.
    odom_topic: topic of the odometry.
    json_out: print a JSON summary.
  """
  from omnistair.io import livox
  from omnistair.io.pointfiles import point_files, read_points, read_tum
  from omnistair.io.ros2 import BagWriter, pose_to_odometry, xyz_to_pointcloud2
  from omnistair.replay import poses_at

  if out.exists():
    raise UsageError(f"--out {out} exists; choose a new folder")
  if not clouds:
    raise UsageError("give at least one point file or folder (--clouds)")
  if (poses is None) == (pose is None):
    raise UsageError("give the robot's poses: --poses FILE (a trajectory) or --pose X Y Z QW QX QY QZ (standing still)")
  if not (rate > 0 and math.isfinite(rate)) or odom_rate < 0 or not math.isfinite(odom_rate):
    raise UsageError(f"--rate must be > 0 and --odom-rate >= 0, got {rate} and {odom_rate}")
  if repeat < 1:
    raise UsageError(f"--repeat must be >= 1, got {repeat}")
  files = point_files(clouds)
  if poses is not None:
    pt, pp, pq = read_tum(poses)
  else:
    q = np.asarray(pose[3:], np.float64)
    if not np.all(np.isfinite(pose)) or np.linalg.norm(q) < 1e-6:
      raise UsageError(f"--pose must be 7 finite numbers with a nonzero quaternion, got {list(pose)}")
    pt, pp, pq = np.array([start]), np.asarray(pose[:3], np.float64)[None], (q / np.linalg.norm(q))[None]
  n = len(files) * repeat
  if stamps is not None:
    try:
      ts = np.loadtxt(stamps, dtype=np.float64, ndmin=1, comments="#")
    except ValueError as e:
      raise InputFileError(f"{stamps}: not one number per line ({e})") from e
    if ts.shape != (n,) or not np.all(np.isfinite(ts)) or np.any(np.diff(ts) <= 0):
      raise InputFileError(f"{stamps}: {ts.size} stamps for {n} clouds; they must be finite and increasing")
  elif poses is not None and len(pt) == n:
    ts = pt.copy()
  else:
    ts = (pt[0] if poses is not None else start) + np.arange(n) / rate
  if poses is not None and (ts[0] < pt[0] - 1e-9 or ts[-1] > pt[-1] + 1e-9):
    raise InputFileError(f"{poses}: the poses span [{pt[0]:.3f}, {pt[-1]:.3f}] s, the clouds [{ts[0]:.3f}, "
                         f"{ts[-1]:.3f}] s: every cloud needs a pose at its stamp")
  if poses is None:  # standing still: odometry from a little before the first cloud to a little after the last
    t_odom = np.arange(ts[0] - 0.1, ts[-1] + 0.1 + 1e-9, 1.0 / odom_rate) if odom_rate else ts
  elif odom_rate:
    t_odom = np.arange(pt[0], pt[-1] + 1e-9, 1.0 / odom_rate)
  else:
    t_odom = pt
  o_pos, o_quat = poses_at(pt, pp, pq, t_odom)
  fid = frame_id or ("mid360" if points_frame == "sensor" else "odom")
  msgtype = "sensor_msgs/msg/PointCloud2" if cloud_type == "pointcloud2" else livox.MSGTYPE
  events = [(float(t), 1, k) for k, t in enumerate(t_odom)] + [(float(t), 0, k) for k, t in enumerate(ts)]
  total = 0
  try:
    with BagWriter(out, {cloud_topic: msgtype, odom_topic: "nav_msgs/msg/Odometry"}, storage=storage) as bag:
      cache: tuple[int, np.ndarray] | None = None
      for t, kind, k in sorted(events):
        if kind == 1:
          bag.write(odom_topic, pose_to_odometry(t, o_pos[k], o_quat[k]), t)
          continue
        i = k // repeat
        if cache is None or cache[0] != i:
          cache = (i, read_points(files[i]))
        pts = cache[1]
        total += len(pts)
        msg = xyz_to_pointcloud2(pts, t, fid) if cloud_type == "pointcloud2" else livox.encode_cdr(t, fid, pts)
        bag.write(cloud_topic, msg, t)
  except BaseException:
    import shutil

    shutil.rmtree(out, ignore_errors=True)  # no half-written bag is left behind
    raise
  doc = {"out": str(out), "storage": storage, "cloud_type": msgtype, "clouds": int(n), "odometry": int(len(t_odom)),
         "points": int(total), "files": len(files), "cloud_stamps": [float(ts[0]), float(ts[-1])],
         "odometry_stamps": [float(t_odom[0]), float(t_odom[-1])], "points_frame": points_frame, "frame_id": fid}
  if json_out:
    print_json(doc, indent=2)
  else:
    print(f"wrote {out}: {n} clouds ({total} points) and {len(t_odom)} odometry messages, "
          f"{ts[0]:.3f}-{ts[-1]:.3f} s", file=sys.stdout)
  return 0

"""`omnistair record` (simulation -> ROS 2 bag) and `omnistair replay` (bag -> maps)."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Literal

import numpy as np

from omnistair.cli.flags import JsonFlag
from omnistair.cli.output import print_json
from omnistair.errors import InputWarning, UsageError

CLOUD_TOPIC = "/livox/lidar"
ODOM_TOPIC = "/dlio/odom_node/odom"
GT_TOPIC = "/omnistair/ground_truth/odom"


def record(out: Path, seconds: float = 10.0, seed: int = 0) -> int:
  """Write the demo run as a ROS 2 bag: Mid-360 clouds (sensor frame, self-filtered) and odometry.

  Topics: /livox/lidar (sensor_msgs/PointCloud2, frame 'mid360', 10 Hz), /dlio/odom_node/odom
  (nav_msgs/Odometry of the pelvis from the drifting odometry, 50 Hz), and the true pelvis pose on
  /omnistair/ground_truth/odom.

  Args:
    out: bag folder to create (must not exist).
    seconds: length of the demo route to record.
    seed: simulation seed.
  """
  from rich.console import Console
  from rich.progress import track

  from omnistair.io.ros2 import BagWriter, pose_to_odometry, xyz_to_pointcloud2
  from omnistair.sim.courses import demo_course, demo_route
  from omnistair.sim.motion import Route, Segment
  from omnistair.sim.pipeline import MappingSim, PipelineCfg

  if not seconds > 0:
    raise UsageError(f"--seconds must be a positive number of seconds, got {seconds}")
  if out.exists():
    raise UsageError(f"--out {out} exists; choose a new folder")
  full = demo_route()
  segs, left = [], seconds
  for s in full.segments:
    if left <= 0:
      break
    segs.append(Segment(min(s.duration, left), s.vx, s.vy, s.wz, s.name, s.gait))
    left -= s.duration
  route = Route(full.start_xy, full.start_yaw, tuple(segs))
  sim = MappingSim(demo_course(), PipelineCfg(with_baseline=False), seed=seed)
  topics = {CLOUD_TOPIC: "sensor_msgs/msg/PointCloud2", ODOM_TOPIC: "nav_msgs/msg/Odometry",
            GT_TOPIC: "nav_msgs/msg/Odometry"}
  n = int(route.duration / sim.cfg.control_dt)
  with BagWriter(out, topics) as bag:
    for step in track(sim.run(route), total=n, description="recording",
                      console=Console(stderr=True)):
      if step.fused:
        bag.write(CLOUD_TOPIC, xyz_to_pointcloud2(step.points_sensor, step.t, "mid360"), step.t)
      bag.write(ODOM_TOPIC, pose_to_odometry(step.t, step.est_pos, step.est_quat), step.t)
      bag.write(GT_TOPIC, pose_to_odometry(step.t, step.base_pos, step.base_quat, frame_id="world"), step.t)
  print(f"wrote {out} ({route.duration:.1f} s)")
  return 0


def main(bag: Path, out: Path | None = None, cloud_topic: str = CLOUD_TOPIC, odom_topic: str = ODOM_TOPIC,
         cloud_frame: Literal["sensor", "odom"] = "sensor", nominal_base_height: float = 0.78,
         reconstruct: bool = True, recon_model: Path | None = None, json_out: JsonFlag = False) -> int:
  """Replay a ROS 2 bag through the rolling map (and EGAU): timings, coverage, saved maps.

  Args:
    bag: ROS 2 bag folder (e.g. from `omnistair record`, or a real G1 + Mid-360 recording).
    out: folder for maps.npz (t, raw, invalid, recon, foot frames).
    cloud_topic: sensor_msgs/PointCloud2 topic.
    odom_topic: nav_msgs/Odometry topic of the base (pelvis).
    cloud_frame: 'sensor' for raw Livox clouds, 'odom' for clouds already in the odometry frame.
    nominal_base_height: pelvis height above the soles for the foot frame (m).
    reconstruct: run the shipped EGAU ONNX model on every map.
    recon_model: reconstruction ONNX file (default: the shipped egau.onnx; omnistair/assets also
      holds egau_int8.onnx and egau_light.onnx, faster on a CPU).
    json_out: print JSON instead of text.
  """
  from omnistair.io.ros2 import read_bag
  from omnistair.perception.recon_onnx import ReconModelError, ReconRunner, rolling_map_cfg
  from omnistair.replay import ReplayCfg, replay

  if not nominal_base_height > 0:
    raise UsageError(f"--nominal-base-height must be a positive height in m, got {nominal_base_height}")
  bag_stats: dict = {}
  events = read_bag(bag, cloud_topic, odom_topic, bag_stats)  # a missing or unreadable bag fails here
  runner = None
  if reconstruct:
    try:
      runner = ReconRunner(recon_model, num_threads=1)
    except ReconModelError as e:
      if recon_model is not None:  # a file the user asked for is never skipped
        raise
      warnings.warn(f"reconstruction skipped: {e}", InputWarning)
  cfg = ReplayCfg(cloud_frame=cloud_frame, nominal_base_height=nominal_base_height,
                  map=rolling_map_cfg(runner))
  gen = replay(events, cfg, reconstruct=None if runner is None else (lambda lm: runner.reconstruct(lm)[0].height))
  frames = []
  while True:
    try:
      frames.append(next(gen))
    except StopIteration as stop:
      stats = stop.value
      break
  cov = np.array([(~f.invalid).mean() for f in frames]) if frames else np.zeros(0)
  ext = np.array([f.extract_ms for f in frames])
  fus = np.array(stats.fuse_ms)
  doc = {"bag": str(bag), "frames": len(frames), "clouds": stats.clouds, "clouds_fused": stats.fused,
         "clouds_without_pose": stats.clouds_without_pose, "odometry": stats.odometry,
         "bad_messages": bag_stats.get("bad_messages", 0),
         "coverage_mean": float(cov.mean()) if cov.size else 0.0,
         "fusion_ms_median": float(np.median(fus)) if fus.size else float("nan"),
         "extract_ms_median": float(np.median(ext)) if ext.size else float("nan"),
         "extract_ms_p99": float(np.percentile(ext, 99)) if ext.size else float("nan")}
  if runner is not None and frames:
    doc["recon_ms_median"] = float(np.median([f.recon_ms for f in frames]))
  if out is not None and frames:
    out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out / "maps.npz", t=np.array([f.t for f in frames]),
                        raw=np.stack([f.height for f in frames]), invalid=np.stack([f.invalid for f in frames]),
                        recon=np.stack([f.recon for f in frames]) if runner is not None else np.zeros(0),
                        frame=np.array([[f.frame.x, f.frame.y, f.frame.z, f.frame.yaw] for f in frames]))
    doc["out"] = str(out)
  elif out is not None:
    warnings.warn(f"no map was extracted (no odometry on {odom_topic}): nothing written to {out}", InputWarning)
  if json_out:
    print_json(doc, indent=2)
  else:
    for k, v in doc.items():
      print(f"  {k:<22} {v:.4g}" if isinstance(v, float) else f"  {k:<22} {v}")
  return 0

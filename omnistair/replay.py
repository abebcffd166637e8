"""Replay recorded data through the onboard pipeline: clouds + odometry -> rolling map -> EGAU.

Works on a stream of :class:`omnistair.io.ros2.BagEvent` (from a ROS 2 bag, or any source):

* each cloud is put in the odometry frame with the odometry pose nearest to its stamp (within
  ``max_pose_gap`` s; otherwise the cloud is dropped and counted) and the base-to-sensor
  extrinsic (clouds already in the odometry frame, e.g. DLIO's deskewed output, skip that
  transform; the extrinsic still places the sensor origin for the range check);
* at ``extract_rate`` Hz of odometry time the local map is extracted for the latest pose, with
  the foot frame's support height at ``base_z - nominal_base_height`` (no joint states are read);
* a reconstructor (the ONNX runner) fills each raw map when given.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np

from omnistair.perception.frames import G1_NOMINAL_BASE_HEIGHT, FootFrame, quat_to_mat
from omnistair.perception.rolling_map import RollingMap, RollingMapCfg, sensor_to_odom


def g1_mid360_extrinsic() -> tuple[np.ndarray, np.ndarray]:
  """(xyz [3], rotation [3, 3]) of the Mid-360 in the pelvis frame, G1 in its default pose."""
  from omnistair.sim.robot import KinematicG1
  from omnistair.sim.scene import build_scene
  from omnistair.terrain.spec import TerrainSpec

  robot = KinematicG1(build_scene(TerrainSpec()))
  robot.set_state(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
  pos, mat = robot.sensor_pose()
  return pos, mat


@dataclass(frozen=True)
class ReplayCfg:
  cloud_frame: str = "sensor"
  """'sensor' (raw Livox clouds: the extrinsic applies) or 'odom' (already in the odometry frame)."""
  extract_rate: float = 50.0
  """Local-map extraction rate in odometry time (Hz)."""
  nominal_base_height: float = G1_NOMINAL_BASE_HEIGHT
  """Pelvis height above the support surface used for the foot frame (m)."""
  max_pose_gap: float = 0.05
  """A cloud farther than this from every odometry stamp is dropped (s)."""
  map: RollingMapCfg = field(default_factory=RollingMapCfg)


@dataclass
class ReplayFrame:
  t: float
  frame: FootFrame
  height: np.ndarray  # [NX, NY] raw
  invalid: np.ndarray  # [NX, NY]
  recon: np.ndarray | None  # [NX, NY]
  extract_ms: float
  recon_ms: float


@dataclass
class ReplayStats:
  clouds: int = 0
  fused: int = 0
  odometry: int = 0
  clouds_without_pose: int = 0
  fuse_ms: list = field(default_factory=list)


def replay(events: Iterable, cfg: ReplayCfg = ReplayCfg(), extrinsic: tuple[np.ndarray, np.ndarray] | None = None,
           reconstruct: Callable | None = None, rolling_map: RollingMap | None = None):
  """Run the pipeline over events; yields a :class:`ReplayFrame` per extraction, returns stats at the end.

  ``reconstruct(local_map) -> height`` is applied to every raw :class:`LocalMap` when given (its
  ``info`` carries the cell inputs a network may take).
  """
  m = rolling_map or RollingMap(cfg.map)
  m.warmup()
  if cfg.cloud_frame not in ("sensor", "odom"):
    raise ValueError(f"cloud_frame must be 'sensor' or 'odom', got {cfg.cloud_frame!r}")
  p_bs, r_bs = extrinsic if extrinsic is not None else g1_mid360_extrinsic()
  stats = ReplayStats()
  poses: list[tuple[float, np.ndarray, np.ndarray]] = []  # recent odometry, oldest first
  pending: list = []  # clouds waiting for an odometry stamp at or after them
  next_extract = -np.inf
  period = 1.0 / cfg.extract_rate

  def fuse(cloud) -> None:
    stamps = np.array([p[0] for p in poses])
    k = int(np.argmin(np.abs(stamps - cloud.t)))
    if abs(stamps[k] - cloud.t) > cfg.max_pose_gap:
      stats.clouds_without_pose += 1
      return
    _, pos, quat = poses[k]
    r_wb = quat_to_mat(quat)
    s_pos, s_mat = pos + r_wb @ p_bs, r_wb @ r_bs  # the sensor origin also serves the range check
    pts = sensor_to_odom(cloud.points, s_pos, s_mat) if cfg.cloud_frame == "sensor" else cloud.points
    t0 = time.perf_counter()
    m.fuse(pts, s_pos, pos, cloud.t)
    stats.fuse_ms.append((time.perf_counter() - t0) * 1e3)
    stats.fused += 1

  for ev in events:
    if ev.kind == "cloud":
      stats.clouds += 1
      pending.append(ev)
    elif ev.kind == "odom":
      stats.odometry += 1
      poses.append((ev.t, ev.pos, ev.quat))
      del poses[:-20]
    while pending and poses and poses[-1][0] >= pending[0].t:
      fuse(pending.pop(0))
    if ev.kind == "odom" and ev.t >= next_extract - 1e-6:
      next_extract = ev.t + period
      frame = FootFrame.from_base(ev.pos, ev.quat, nominal_height=cfg.nominal_base_height)
      t0 = time.perf_counter()
      lm = m.extract(frame, ev.t, ev.pos)
      ext_ms = (time.perf_counter() - t0) * 1e3
      rec, rec_ms = None, float("nan")
      if reconstruct is not None:
        t0 = time.perf_counter()
        rec = reconstruct(lm)
        rec_ms = (time.perf_counter() - t0) * 1e3
      yield ReplayFrame(ev.t, frame, lm.height, lm.invalid, rec, ext_ms, rec_ms)
  for cloud in pending:  # clouds after the last odometry message
    if poses:
      fuse(cloud)
  return stats

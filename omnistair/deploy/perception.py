"""The onboard perception of the controller (paper Sec. III-B, Fig. 2 B): clouds in, policy maps out.

Each cloud (sensor frame, with the sensor's pose on the base at its stamp) is expressed in the
odometry frame with the base pose *interpolated to the cloud's stamp*
(:class:`~omnistair.deploy.odometry.OdometryBuffer`) and fused into the rolling map (10 Hz), on the
caller's thread (deterministic, for lockstep simulation) or on the fusion thread
(:class:`~omnistair.perception.runtime.AsyncFusion`, on the robot). Every control tick the map is
extracted for the current foot frame and, with a reconstruction model, completed by EGAU inside its
guardrails (:mod:`omnistair.perception.guardrails`); the policy takes the reconstructed heights
(``egau``) or the raw ones with 0 in unmeasured cells (``raw``, the value the training's dropout gives
them). Where too little is measured the guardrails fall back to the raw map, which the policy then
takes as in ``raw`` mode; such ticks are counted (``recon_fallbacks``), and so are the outlier cells
removed (``recon_outliers``) and the cells whose output was bounded (``recon_clamped``).

A cloud without a pose at its stamp is dropped and counted (``clouds_without_pose``); a malformed one
(``bad_clouds``) too. The map's age is the time since the newest fused cloud's stamp.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from omnistair.deploy.messages import Cloud
from omnistair.deploy.odometry import OdometryBuffer
from omnistair.perception.frames import FootFrame, quat_to_mat
from omnistair.perception.local_map import LocalMap
from omnistair.perception.recon_onnx import ReconRunner, rolling_map_cfg
from omnistair.perception.rolling_map import RollingMap, RollingMapCfg, sensor_to_odom
from omnistair.perception.runtime import AsyncFusion


@dataclass(frozen=True)
class PolicyMap:
  """The map the policy takes at one tick, with what it came from."""

  height: np.ndarray  # float32 [NX, NY], metres in the foot frame
  age: float | None  # s since the newest fused cloud (None: nothing fused yet)
  local: LocalMap | None = None  # the raw extraction
  edge_prob: np.ndarray | None = None  # EGAU's edge probability
  extract_ms: float = 0.0
  recon_ms: float = 0.0
  guardrails: dict | None = None  # what EGAU's guardrails did (LocalMap.info["guardrails"]); None without EGAU


class OnboardPerception:
  """Rolling map (+ EGAU) fed by clouds and odometry; :meth:`policy_map` once per control tick."""

  def __init__(self, odometry: OdometryBuffer, recon: ReconRunner | None = None,
               map_cfg: RollingMapCfg = RollingMapCfg(), asynchronous: bool = False):
    self.odometry = odometry
    self.recon = recon
    self.map = RollingMap(rolling_map_cfg(recon, map_cfg))
    self.fusion: AsyncFusion | None = None
    if asynchronous:
      self.fusion = AsyncFusion(self.map).start()
    else:
      self.map.warmup()
    if recon is not None:  # onnxruntime's first run allocates and is slow: not in the first tick (the bare
      empty = LocalMap.empty(0.0)  # network: the guardrails would fall back on the empty map and skip it)
      recon.run(empty.height, empty.invalid, self._zero_cells())
    self.stats = {"clouds": 0, "clouds_without_pose": 0, "bad_clouds": 0, "fuse_ms_total": 0.0,
                  "recon_fallbacks": 0, "recon_outliers": 0, "recon_clamped": 0}
    self.last_fuse_ms = float("nan")

  def _zero_cells(self) -> dict:
    from omnistair.perception.local_map import zero_cell_inputs

    return zero_cell_inputs(self.recon.cell_inputs) if self.recon is not None else {}

  @property
  def mode(self) -> str:
    return "egau" if self.recon is not None else "raw"

  def close(self) -> None:
    if self.fusion is not None:
      self.fusion.stop()
      self.fusion = None

  def add_cloud(self, cloud: Cloud) -> str:
    """Fuse one cloud at the pose of its stamp; returns 'fused', 'queued', 'no_pose' or 'bad_cloud'."""
    self.stats["clouds"] += 1
    pts = np.asarray(cloud.points)
    try:
      s_pos_b = np.asarray(cloud.sensor_pos_b, np.float64).reshape(3)
      s_mat_b = np.asarray(cloud.sensor_mat_b, np.float64).reshape(3, 3)
    except ValueError:
      self.stats["bad_clouds"] += 1
      return "bad_cloud"
    if pts.ndim != 2 or pts.shape[1] < 3 or not np.issubdtype(pts.dtype, np.number):
      self.stats["bad_clouds"] += 1
      return "bad_cloud"
    pose = self.odometry.pose_at(float(cloud.t))
    if pose is None:
      self.stats["clouds_without_pose"] += 1
      return "no_pose"
    pos, quat = pose
    r = quat_to_mat(quat)
    s_pos = pos + r @ s_pos_b
    pts_odom = sensor_to_odom(pts[:, :3], s_pos, r @ s_mat_b)
    if self.fusion is not None:
      self.fusion.submit(pts_odom, s_pos, pos, float(cloud.t))
      return "queued"
    t0 = time.perf_counter()
    self.map.fuse(pts_odom, s_pos, pos, float(cloud.t))
    self.last_fuse_ms = (time.perf_counter() - t0) * 1e3
    self.stats["fuse_ms_total"] += self.last_fuse_ms
    return "fused"

  def age(self, t: float) -> float | None:
    snap = self.map.snapshot
    return None if snap is None else float(t - snap.t)

  def policy_map(self, t: float, frame: FootFrame, base_pos: np.ndarray) -> PolicyMap:
    """Extraction for the foot frame at time t, then EGAU in its guardrails when a model is given (the
    raw map with 0 in unmeasured cells where they fall back)."""
    t0 = time.perf_counter()
    local = self.map.extract(frame, t, base_pos)
    t1 = time.perf_counter()
    if self.recon is None:
      return PolicyMap(local.height.astype(np.float32, copy=False), self.age(t), local, None, (t1 - t0) * 1e3)
    recon, edge = self.recon.reconstruct(local)
    t2 = time.perf_counter()
    g = recon.info["guardrails"]
    self.stats["recon_fallbacks"] += int(g["fallback"])
    self.stats["recon_outliers"] += g["outliers"]
    self.stats["recon_clamped"] += g["clamped"]
    return PolicyMap(recon.height.astype(np.float32, copy=False), self.age(t), local, edge, (t1 - t0) * 1e3,
                     (t2 - t1) * 1e3, g)

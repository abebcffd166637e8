"""The full perception front end in simulation: kinematic G1 -> Mid-360 -> odometry -> maps.

Per 0.1 s LiDAR frame the cloud is expressed in the odometry frame with the *estimated* pose and
fused into the rolling map (and the probabilistic baseline when enabled). Per 0.02 s control
step both maps are extracted for the estimated foot frame and compared with the ground truth in
the true foot frame (a constant odometry offset therefore costs nothing; drift during the map's
memory does, as on the robot).

Foot frame in simulation: the true support height is the terrain under the lower sole; the
estimated one is the estimated base height minus the (exactly known) leg height, as leg
kinematics would give on the robot.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Iterator

import numpy as np

from omnistair.perception.frames import FootFrame, quat_to_mat, rpy_to_quat
from omnistair.perception.local_map import CELL_ARRAY_SHAPES, LocalMap
from omnistair.perception.rolling_map import RollingMap, RollingMapCfg, sensor_to_odom
from omnistair.sim.motion import Route, Segment, sample_route
from omnistair.terrain.ground_truth import ground_truth_map
from omnistair.terrain.heights import height_at
from omnistair.terrain.spec import TerrainSpec

if TYPE_CHECKING:
  from omnistair.sim.lidar import Mid360Cfg
  from omnistair.sim.odometry import OdometryCfg


@dataclass(frozen=True)
class PipelineCfg:
  control_dt: float = 0.02
  """Extraction / policy period (s): 50 Hz."""
  lidar_dt: float = 0.1
  """LiDAR frame and fusion period (s): 10 Hz."""
  stride: float = 0.22
  """Foot travel per half gait cycle at 0.7 m/s is scaled from this (m)."""
  bob_amplitude: float = 0.015
  """Vertical base oscillation at twice the step frequency (m)."""
  tilt_amplitude: float = 0.03
  """Roll / pitch sway of the base (rad)."""
  with_baseline: bool = True
  map: RollingMapCfg = field(default_factory=RollingMapCfg)


@dataclass
class StepResult:
  """One control step of the pipeline."""

  t: float
  base_pos: np.ndarray
  base_quat: np.ndarray
  est_pos: np.ndarray
  est_quat: np.ndarray
  frame_true: FootFrame
  frame_est: FootFrame
  gt: np.ndarray  # [NX, NY]
  local: LocalMap
  baseline: LocalMap | None
  segment: int
  fused: bool
  fuse_ms: float = float("nan")
  extract_ms: float = float("nan")
  baseline_fuse_ms: float = float("nan")
  baseline_extract_ms: float = float("nan")
  points_odom: np.ndarray | None = None  # [N, 3] the fused cloud, on fusion steps
  sensor_origin: np.ndarray | None = None  # [3] estimated sensor position, on fusion steps
  points_sensor: np.ndarray | None = None  # [N, 3] the same cloud in the sensor frame (float32)


class MappingSim:
  """Runs routes through the whole front end on one terrain."""

  def __init__(self, spec: TerrainSpec, cfg: PipelineCfg = PipelineCfg(), seed: int = 0,
               lidar_cfg=None, odom_cfg=None):
    from omnistair.sim.lidar import Mid360, Mid360Cfg
    from omnistair.sim.odometry import DriftingOdometry, OdometryCfg
    from omnistair.sim.robot import KinematicG1
    from omnistair.sim.scene import build_scene

    self.spec = spec
    self.cfg = cfg
    self.rng = np.random.default_rng(seed)
    self.model = build_scene(spec)
    self.robot = KinematicG1(self.model)
    self.lidar = Mid360(self.model, lidar_cfg or Mid360Cfg(), self.rng)
    self.odom = DriftingOdometry(odom_cfg or OdometryCfg(), self.rng)
    self.map = RollingMap(cfg.map)
    self.self_filtered = 0
    self.baseline = None
    if cfg.with_baseline:
      from omnistair.perception.prob_map import ProbElevationMap

      self.baseline = ProbElevationMap()
      self.baseline.warmup()  # compile its kernels outside the timed loop
    self.map.warmup()

  def _pose(self, xy, yaw, phase, v_body, stepping):
    """Place the robot for a route sample; returns (base_pos, base_quat, support_z)."""
    from omnistair.sim.robot import gait_base_height, gait_joint_pos

    c = self.cfg
    stride_x = c.stride * v_body[0] / 0.7
    stride_y = c.stride * v_body[1] / 0.7
    joints = gait_joint_pos(phase if stepping else 0.0, stride=stride_x, lateral=stride_y,
                            lift=0.08 if stepping else 0.0)
    w = 2 * math.pi * phase
    roll = c.tilt_amplitude * math.sin(w) if stepping else 0.0
    pitch = 0.5 * c.tilt_amplitude * math.sin(2 * w) if stepping else 0.0
    quat = rpy_to_quat(roll, pitch, yaw)
    self.robot.set_state(np.array([xy[0], xy[1], 1.0]), quat, joints)
    soles = self.robot.sole_positions()
    h = height_at(self.spec, soles[:, 0], soles[:, 1])
    support = float(h.min())
    bob = c.bob_amplitude * math.cos(2 * w) if stepping else 0.0
    base_z = float(h.mean()) + gait_base_height() + bob
    base = np.array([xy[0], xy[1], base_z])
    self.robot.set_state(base, quat, joints)
    return base, quat, support

  def run(self, route: Route, every: int = 1) -> Iterator[StepResult]:
    """Yield every ``every``-th control step of a route (fusion happens regardless)."""
    c = self.cfg
    samples = sample_route(route, c.control_dt)
    fuse_every = max(1, int(round(c.lidar_dt / c.control_dt)))
    for k in range(samples.t.shape[0]):
      t = float(samples.t[k]) + c.control_dt  # t > 0 from the first step
      base, quat, support = self._pose(samples.xy[k], samples.yaw[k], samples.phase[k],
                                       samples.v_body[k], bool(samples.stepping[k]))
      est_pos, est_quat = self.odom.update(t, base, quat)
      est_pos = np.asarray(est_pos, float)
      est_quat = np.asarray(est_quat, float)
      fused = k % fuse_every == 0
      res = dict(fuse_ms=float("nan"), baseline_fuse_ms=float("nan"), points_odom=None, sensor_origin=None,
                 points_sensor=None)
      if fused:
        scan = self.lidar.scan(self.robot.data)
        # Base-to-sensor extrinsic from the robot's kinematics, applied to the estimated base pose.
        r_wb = quat_to_mat(quat)
        r_bs = r_wb.T @ scan.sensor_mat
        p_bs = r_wb.T @ (scan.sensor_pos - base)
        r_est = quat_to_mat(est_quat)
        s_pos = est_pos + r_est @ p_bs
        s_mat = r_est @ r_bs
        # Self-filter: returns off the robot's own links are removed before mapping (as a
        # link-geometry self-filter does on the robot); in simulation the hit geom is known exactly.
        body = np.asarray(scan.hit_robot, bool)
        self.self_filtered += int(body.sum())
        pts_sensor = scan.points_sensor[~body]
        pts = sensor_to_odom(pts_sensor, s_pos, s_mat)
        t0 = time.perf_counter()
        self.map.fuse(pts, s_pos, est_pos, t)
        res["fuse_ms"] = (time.perf_counter() - t0) * 1e3
        if self.baseline is not None:
          t0 = time.perf_counter()
          self.baseline.fuse(pts, s_pos, est_pos, t)
          res["baseline_fuse_ms"] = (time.perf_counter() - t0) * 1e3
        res["points_odom"] = pts
        res["sensor_origin"] = s_pos
        res["points_sensor"] = pts_sensor
      if k % every:
        continue
      frame_true = FootFrame.from_base(base, quat, support_z=support)
      frame_est = FootFrame.from_base(est_pos, est_quat, support_z=est_pos[2] - (base[2] - support))
      t0 = time.perf_counter()
      local = self.map.extract(frame_est, t, est_pos)
      extract_ms = (time.perf_counter() - t0) * 1e3
      base_map, base_ms = None, float("nan")
      if self.baseline is not None:
        t0 = time.perf_counter()
        base_map = self.baseline.extract(frame_est, t)
        base_ms = (time.perf_counter() - t0) * 1e3
      yield StepResult(t, base, quat, est_pos, est_quat, frame_true, frame_est,
                       ground_truth_map(self.spec, frame_true), local, base_map, int(samples.segment[k]),
                       fused, extract_ms=extract_ms, baseline_extract_ms=base_ms, **res)


def noiseless_sensing() -> tuple[Mid360Cfg, OdometryCfg]:
  """(lidar, odometry) configs with no range noise and a perfect pose (ray drop and occlusion kept):
  what error remains in a map comes from the 2.5D rasterization itself."""
  from omnistair.sim.lidar import Mid360Cfg
  from omnistair.sim.odometry import OdometryCfg

  lidar = dataclasses.replace(Mid360Cfg(), noise_sigma0=0.0, noise_sigma_per_m=0.0)
  odom = dataclasses.replace(OdometryCfg(), pos_rw=0.0, z_rw=0.0, yaw_rw=0.0, pos_noise=0.0, yaw_noise=0.0,
                             rp_noise=0.0)
  return lidar, odom


@dataclass(frozen=True)
class FrameSample:
  """One training/evaluation sample for the reconstruction network."""

  raw: np.ndarray  # [NX, NY] float32, 0 where invalid
  invalid: np.ndarray  # [NX, NY] bool
  gt: np.ndarray  # [NX, NY] float32
  t: float
  info: dict
  cell_offset: np.ndarray | None = None  # [NX, NY, 2] float32, chosen returns' centroid off the cell centre (cells)


def spawn_pose(spec: TerrainSpec, rng: np.random.Generator) -> tuple[tuple[float, float], float]:
  """A start pose on the first stairs (or slope) feature, away from its sides, random heading."""
  from omnistair.terrain.spec import Slope, Stairs

  feats = [f for f in spec.walkable() if isinstance(f, (Stairs, Slope))]  # never an overhead flight
  if not feats:
    return (float(rng.uniform(-0.5, 0.5)), float(rng.uniform(-0.5, 0.5))), float(rng.uniform(-math.pi, math.pi))
  f = feats[int(rng.integers(len(feats)))]
  length = f.length
  u = float(rng.uniform(-0.8, length + 0.2))
  v = float(rng.uniform(-1.0, 1.0)) * max(0.0, f.width / 2 - 1.2)
  c, s = math.cos(f.yaw), math.sin(f.yaw)
  return (f.origin[0] + c * u - s * v, f.origin[1] + s * u + c * v), float(rng.uniform(-math.pi, math.pi))


MAX_DROP = 0.25
"""Largest height jump between neighbouring ground-truth cells that a sampled route may see (m):
above every curriculum riser (0.23 m), below the sides and ends of a free-standing flight."""


def route_stays_on_terrain(spec: TerrainSpec, route: Route, max_drop: float = MAX_DROP, dt: float = 0.25) -> bool:
  """True when no ground-truth map along the route holds a jump above ``max_drop`` (no cliff in view)."""
  samples = sample_route(route, dt)
  for xy, yaw in zip(samples.xy, samples.yaw):  # a few dozen poses per route
    gt = ground_truth_map(spec, FootFrame(float(xy[0]), float(xy[1]), 0.0, float(yaw)))
    if max(np.abs(np.diff(gt, axis=0)).max(), np.abs(np.diff(gt, axis=1)).max()) > max_drop:
      return False
  return True


WALK_IN_SPEED = (0.3, 0.6)
DEFAULT_WARMUP = 2.5
"""Seconds simulated before the first recorded frame of :func:`generate_frames` by default (s)."""
"""Speed range of the warm-up walk into the spawn pose (m/s)."""


def walk_in(rng: np.random.Generator, spawn_xy: tuple[float, float], yaw: float, duration: float,
            speed: tuple[float, float] = WALK_IN_SPEED) -> tuple[tuple[float, float], Segment]:
  """(start_xy, segment): a straight walk of ``duration`` s, in a random body-frame direction at a
  random speed and fixed heading ``yaw``, that ends at ``spawn_xy``."""
  v = float(rng.uniform(*speed))
  heading = float(rng.uniform(-math.pi, math.pi))
  vx, vy = v * math.cos(heading), v * math.sin(heading)
  c, s = math.cos(yaw), math.sin(yaw)
  wx, wy = c * vx - s * vy, s * vx + c * vy  # world velocity
  return (spawn_xy[0] - wx * duration, spawn_xy[1] - wy * duration), Segment(duration, vx, vy, 0.0, "walk_in")


def generate_frames(spec: TerrainSpec, seed: int, n_frames: int, randomize_motion: bool = True,
                    warmup: float = DEFAULT_WARMUP, every: int = 5, cfg: PipelineCfg | None = None,
                    lidar_cfg=None, odom_cfg=None, max_tries: int = 20,
                    walk_in_warmup: bool = False) -> Iterator[FrameSample]:
  """``n_frames`` samples (every ``every``-th control step after ``warmup`` s) from random motion.

  ``walk_in_warmup=False`` (cold start): the robot appears at the spawn pose at t = 0 with an
  empty map and moves at random from there, so the first recorded frames show a map still filling
  (the inverted head-mounted Mid-360 never sees the ground within ~0.94 m of the head).
  ``walk_in_warmup=True``: the warm-up is a straight walk (:func:`walk_in`) that ends at the spawn
  pose, as when a robot walks up to a flight, so recording starts with the map in steady state.

  The route is redrawn (up to ``max_tries`` times, deterministically) until its maps never show
  a drop above :data:`MAX_DROP`, so the data holds stairs, slopes and boxes but not the sides of
  a free-standing flight; ``info['route_ok']`` says whether the last draw met that.
  """
  from omnistair.sim.motion import random_route

  cfg = cfg or PipelineCfg(with_baseline=False)
  sim = MappingSim(spec, cfg, seed=seed, lidar_cfg=lidar_cfg, odom_cfg=odom_cfg)
  rng = np.random.default_rng([seed, 1])
  # The route's length: the recorded frames and 1 s to spare, after the warm-up unless a walk-in is the warm-up
  # (summed in this order: the float sum fixes the route, so a dataset's bytes depend on it).
  duration = (n_frames * every * cfg.control_dt + 1.0) if walk_in_warmup else (
    warmup + n_frames * every * cfg.control_dt + 1.0)
  ok = False
  for _ in range(max_tries):
    start, yaw = spawn_pose(spec, rng)
    lead: tuple[Segment, ...] = ()
    if walk_in_warmup:
      start, seg = walk_in(rng, start, yaw, warmup)
      lead = (seg,)
    if randomize_motion:
      route = random_route(rng, start, yaw, duration)
    else:
      route = Route(start, yaw, (Segment(duration, 0.5, 0.0, 0.0, "forward"),))
    route = Route(route.start_xy, yaw, lead + route.segments)
    ok = route_stays_on_terrain(spec, route)
    if ok:
      break
  produced = 0
  for step in sim.run(route, every=every):
    if step.t < warmup:
      continue
    lm = step.local
    yield FrameSample(lm.height.copy(), lm.invalid.copy(), step.gt, step.t,
                      {"seed": seed, "segment": step.segment, "terrain": spec.name, "route_ok": ok,
                       "base_pos": step.base_pos.tolist(), "yaw": step.frame_true.yaw},
                      **{k: lm.info.get(k) for k in CELL_ARRAY_SHAPES})
    produced += 1
    if produced >= n_frames:
      return

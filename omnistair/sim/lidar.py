"""Livox Mid-360 simulation: the real scan pattern cast with ``mujoco.mj_multiRay``, range noise and ray drop.

Pattern: mujoco-lidar's ``scan_mode/mid360.npy`` (800,000 (azimuth, elevation) pairs measured from
the real sensor, 360 deg x -7..52 deg in the sensor frame). Each 0.1 s frame takes the next
``rays_per_frame`` (24,000) pairs as a sliding window that wraps around the pattern, as Livox's
simulator (and mujoco-lidar's ``LivoxGenerator``) does. All rays of a frame are cast from the pose
of the ``mid360`` site at scan time (no motion distortion within the frame).

Rays hit the terrain (geom group 0) and the robot's visual meshes (group 2), excluding the body the
sensor sits in (``torso_link``: head shell and torso), so the blind zone under the robot and the
shadows of shoulders, arms and legs come from the geometry itself.

Return model, per ray with a hit at true range ``r`` (m), unit direction ``d`` and surface normal ``n``:

* range gate: no return unless ``min_range <= r <= max_range`` (counted in ``n_no_hit``);
* random drop with probability ``p_random`` (counted in ``n_dropped_random``);
* geometric drop (counted in ``n_dropped_incidence``) with probability
  ``1 - (1 - p_inc) * (1 - p_steep)``:

  - incidence ``theta = acos(|d . n|)``:
    ``p_inc = incidence_drop_max * smoothstep((theta - incidence_start) / (incidence_end - incidence_start))``
    (grazing returns are lost; applies to every surface);
  - local terrain gradient, surface tilt ``alpha = acos(|n_z|)`` (0 on treads, 90 deg on risers):
    ``p_steep = steep_drop_max * smoothstep((alpha - steep_start) / (steep_end - steep_start))``
    (terrain geoms only): the empirical loss of solid-state LiDAR returns on stair risers that the
    paper simulates (Sec. III-B-2);

* range noise along the ray: ``r' = r + N(0, sigma(r))`` with
  ``sigma(r) = noise_sigma0 + noise_sigma_per_m * r`` (defaults: 1.5 cm + 0.05 cm/m, i.e. 2.0 cm at
  10 m, the Mid-360 datasheet's 1-sigma range precision).

``smoothstep(x) = 3x^2 - 2x^3`` on [0, 1] (clamped).
"""

from __future__ import annotations

import functools
import importlib.util
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from omnistair.sim.scene import ROBOT_VISUAL_GROUP, TERRAIN_GROUP

PATTERN_NAME = "mid360"


@dataclass(frozen=True)
class Mid360Cfg:
  """Mid-360 simulation parameters (see the module docstring for the return model)."""

  rays_per_frame: int = 24000  # pattern pairs per frame (the real sensor: 200k pts/s at 10 Hz)
  frame_dt: float = 0.1  # s per frame
  min_range: float = 0.1  # m; closer hits give no return (and block the ray)
  max_range: float = 40.0  # m (Mid-360: 40 m at 10 % reflectivity)
  noise_sigma0: float = 0.015  # m, range noise sigma at r = 0
  noise_sigma_per_m: float = 0.0005  # m per m of range: sigma(10 m) = 0.02 m
  p_random: float = 0.02  # random drop probability per return
  incidence_start: float = math.radians(70.0)  # rad: incidence drop starts
  incidence_end: float = math.radians(88.0)  # rad: incidence drop reaches incidence_drop_max
  incidence_drop_max: float = 0.8
  steep_start: float = math.radians(45.0)  # rad of surface tilt: steep-face drop starts
  steep_end: float = math.radians(80.0)  # rad of surface tilt: full steep-face drop
  steep_drop_max: float = 0.6  # drop probability on vertical terrain faces (stair risers)
  geom_groups: tuple[int, ...] = (TERRAIN_GROUP, ROBOT_VISUAL_GROUP)  # groups the rays hit
  exclude_body: str = "torso_link"  # body holding the sensor (head shell), invisible to the rays
  site: str = "mid360"
  pattern: str = PATTERN_NAME  # name of a mujoco-lidar scan_mode file, or a path to a .npy
  start_index: int = 0  # first pattern index of the first frame

  def sigma(self, r: np.ndarray) -> np.ndarray:
    """Range noise standard deviation (m) at range r (m)."""
    return self.noise_sigma0 + self.noise_sigma_per_m * np.asarray(r)


@dataclass
class LidarScan:
  """One Mid-360 frame: returns in the sensor frame and their ground truth in the world."""

  points_sensor: np.ndarray  # float32 [N, 3], noisy returns in the sensor (site) frame
  points_world: np.ndarray  # float64 [N, 3], true hit points of the same returns (before noise)
  sensor_pos: np.ndarray  # [3] world position of the sensor
  sensor_mat: np.ndarray  # [3, 3] sensor-to-world rotation
  n_rays: int  # rays cast
  n_dropped_incidence: int  # hits dropped by the incidence / steep-face model
  n_dropped_random: int  # hits dropped at random
  n_no_hit: int  # rays without a hit in [min_range, max_range]
  hit_robot: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # bool [N], ground truth
  stamp: float = 0.0  # s, scan time (the caller's clock)

  @property
  def n_returns(self) -> int:
    return int(self.points_sensor.shape[0])


def pattern_path(name: str = PATTERN_NAME) -> Path:
  """Path of a mujoco-lidar scan pattern (``name`` may also be a path to a .npy file)."""
  p = Path(name)
  if p.suffix == ".npy" and p.exists():
    return p
  found = importlib.util.find_spec("mujoco_lidar")
  if found is None or not found.submodule_search_locations:
    raise FileNotFoundError("mujoco-lidar is not installed: the Mid-360 pattern ships with it")
  path = Path(list(found.submodule_search_locations)[0]) / "scan_mode" / f"{name}.npy"
  if not path.exists():
    raise FileNotFoundError(f"scan pattern not found: {path}")
  return path


@functools.lru_cache(maxsize=4)
def load_pattern(name: str = PATTERN_NAME) -> tuple[np.ndarray, np.ndarray]:
  """(angles [P, 2] float64 (azimuth, elevation) rad, unit directions [P, 3] float64) of a pattern."""
  ang = np.load(pattern_path(name)).astype(np.float64)
  if ang.ndim != 2 or ang.shape[1] != 2:
    raise ValueError(f"scan pattern {name}: expected [P, 2] angles, got {ang.shape}")
  theta, phi = ang[:, 0], ang[:, 1]
  dirs = np.stack([np.cos(phi) * np.cos(theta), np.cos(phi) * np.sin(theta), np.sin(phi)], axis=-1)
  ang.setflags(write=False)
  dirs.setflags(write=False)
  return ang, dirs


def smoothstep(x: np.ndarray) -> np.ndarray:
  """3x^2 - 2x^3 of x clamped to [0, 1]."""
  x = np.clip(x, 0.0, 1.0)
  return x * x * (3.0 - 2.0 * x)


def drop_probabilities(cfg: Mid360Cfg, cos_inc: np.ndarray, abs_nz: np.ndarray,
                       is_terrain: np.ndarray) -> np.ndarray:
  """Geometric drop probability of hits from |cos incidence| [M], |n_z| [M] and a terrain mask [M]."""
  theta = np.arccos(np.clip(cos_inc, 0.0, 1.0))
  p_inc = cfg.incidence_drop_max * smoothstep((theta - cfg.incidence_start) / (cfg.incidence_end - cfg.incidence_start))
  tilt = np.arccos(np.clip(abs_nz, 0.0, 1.0))
  p_steep = cfg.steep_drop_max * smoothstep((tilt - cfg.steep_start) / (cfg.steep_end - cfg.steep_start))
  p_steep = np.where(is_terrain, p_steep, 0.0)
  return 1.0 - (1.0 - p_inc) * (1.0 - p_steep)


class Mid360:
  """Simulated Livox Mid-360 on the ``mid360`` site of a :func:`omnistair.sim.scene.build_scene` model."""

  def __init__(self, model: mujoco.MjModel, cfg: Mid360Cfg = Mid360Cfg(), rng: np.random.Generator | None = None):
    self.model = model
    self.cfg = cfg
    self.rng = rng if rng is not None else np.random.default_rng(0)
    self.site_id = model.site(cfg.site).id
    self.exclude_body_id = model.body(cfg.exclude_body).id if cfg.exclude_body else -1
    self.geomgroup = np.zeros(6, dtype=np.uint8)
    for g in cfg.geom_groups:
      self.geomgroup[g] = 1
    self.angles, self.dirs = load_pattern(cfg.pattern)  # [P, 2], [P, 3]
    self.n_pattern = self.dirs.shape[0]
    n = cfg.rays_per_frame
    if not 0 < n <= self.n_pattern:
      raise ValueError(f"Mid360Cfg.rays_per_frame must be in (0, {self.n_pattern}], got {n}")
    self.index = int(cfg.start_index) % self.n_pattern
    self._geomid = np.empty(n, dtype=np.int32)
    self._dist = np.empty(n, dtype=np.float64)
    self._normal = np.empty(3 * n, dtype=np.float64)
    self.last_raycast_s = 0.0

  def next_window(self) -> np.ndarray:
    """Pattern indices of the next frame, [rays_per_frame]; advances and wraps the window."""
    idx = (self.index + np.arange(self.cfg.rays_per_frame)) % self.n_pattern
    self.index = (self.index + self.cfg.rays_per_frame) % self.n_pattern
    return idx

  def sensor_pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """World (pos [3], mat [3, 3]) of the sensor site (after mj_kinematics / mj_forward)."""
    return data.site_xpos[self.site_id].copy(), data.site_xmat[self.site_id].reshape(3, 3).copy()

  def cast(self, data: mujoco.MjData, pos: np.ndarray, world_dirs: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw mj_multiRay from pos [3] along world_dirs [n, 3]: (geom id [n] or -1, dist [n], normals [n, 3])."""
    # The returned arrays are buffers reused by the next call; hits beyond max_range may be reported.
    n = world_dirs.shape[0]
    if n != self._geomid.shape[0]:
      self._geomid = np.empty(n, dtype=np.int32)
      self._dist = np.empty(n, dtype=np.float64)
      self._normal = np.empty(3 * n, dtype=np.float64)
    vec = np.ascontiguousarray(world_dirs, dtype=np.float64).reshape(-1)
    mujoco.mj_multiRay(self.model, data, np.ascontiguousarray(pos, dtype=np.float64), vec, self.geomgroup, 1,
                       self.exclude_body_id, self._geomid, self._dist, self._normal, n, self.cfg.max_range)
    return self._geomid, self._dist, self._normal.reshape(n, 3)

  def scan(self, data: mujoco.MjData, stamp: float = 0.0) -> LidarScan:
    """Cast the next frame from the current site pose of ``data`` and apply the return model."""
    cfg = self.cfg
    pos, mat = self.sensor_pose(data)
    start = self.index
    if start + cfg.rays_per_frame <= self.n_pattern:  # contiguous window: a view, no copy
      self.index = (start + cfg.rays_per_frame) % self.n_pattern
      local = self.dirs[start:start + cfg.rays_per_frame]  # [n, 3] sensor frame
    else:
      local = self.dirs[self.next_window()]  # [n, 3] sensor frame
    world = local @ mat.T  # [n, 3]
    t0 = time.perf_counter()
    geomid, dist, normal = self.cast(data, pos, world)
    self.last_raycast_s = time.perf_counter() - t0
    n = local.shape[0]

    hit = (geomid >= 0) & (dist >= cfg.min_range) & (dist <= cfg.max_range)
    hit_idx = np.flatnonzero(hit)  # [M]
    m = hit_idx.shape[0]
    gid = geomid[hit_idx]
    r = dist[hit_idx]  # [M]
    d = world[hit_idx]  # [M, 3]
    nrm = normal[hit_idx]  # [M, 3]
    is_terrain = self.model.geom_bodyid[gid] == 0  # [M]
    cos_inc = np.abs(np.einsum("ij,ij->i", d, nrm))
    p_geo = drop_probabilities(cfg, cos_inc, np.abs(nrm[:, 2]), is_terrain)
    u = self.rng.random((2, m))
    drop_rand = u[0] < cfg.p_random
    drop_geo = ~drop_rand & (u[1] < p_geo)
    keep = ~(drop_rand | drop_geo)

    r_k = r[keep]
    noisy = r_k + self.rng.standard_normal(r_k.shape[0]) * cfg.sigma(r_k)
    sel = hit_idx[keep]
    points_sensor = (local[sel] * noisy[:, None]).astype(np.float32)
    points_world = pos + world[sel] * r_k[:, None]
    return LidarScan(
      points_sensor=points_sensor, points_world=points_world, sensor_pos=pos, sensor_mat=mat, n_rays=n,
      n_dropped_incidence=int(drop_geo.sum()), n_dropped_random=int(drop_rand.sum()), n_no_hit=int(n - m),
      hit_robot=~is_terrain[keep], stamp=float(stamp))


def default_bench_terrain():
  """The bench's stair scene: 0.15 m x 0.30 m flight 1 m ahead of the robot, 0.15 x 0.20 m one to its left."""
  from omnistair.terrain.spec import Stairs, TerrainSpec

  ahead = Stairs(origin=(1.0, 0.0), yaw=0.0, width=2.0, treads=(0.30,) * 5 + (1.5,), risers=(0.15,) * 6)
  left = Stairs(origin=(0.0, 1.2), yaw=math.pi / 2, width=1.5, treads=(0.20,) * 5 + (1.5,),
                risers=(0.15,) * 6)
  return TerrainSpec((ahead, left), name="bench_stairs")


def bench_lidar(n_frames: int = 50, seed: int = 0, cfg: Mid360Cfg = Mid360Cfg(), terrain=None) -> dict:
  """Per-frame time of Mid360.scan on a stair scene (default :func:`default_bench_terrain`) with a walking
  G1 (one thread)."""
  from omnistair.sim.robot import KinematicG1, gait_base_height, gait_joint_pos
  from omnistair.sim.scene import build_scene

  t0 = time.perf_counter()
  model = build_scene(terrain if terrain is not None else default_bench_terrain())
  build_s = time.perf_counter() - t0
  robot = KinematicG1(model)
  lidar = Mid360(model, cfg, np.random.default_rng(seed))
  times, cpu_times, cast_times, returns, robot_hits = [], [], [], [], []
  for k in range(n_frames + 3):  # 3 warm-up frames
    phase = (k * cfg.frame_dt / 0.8) % 1.0  # 0.8 s gait cycle
    robot.set_state(np.array([(0.3 * k * cfg.frame_dt) % 0.6, 0.0, gait_base_height()]),
                    np.array([1.0, 0.0, 0.0, 0.0]), gait_joint_pos(phase, stride=0.3, lift=0.1))
    t, c = time.perf_counter(), time.thread_time()
    scan = lidar.scan(robot.data)
    dt, dc = time.perf_counter() - t, time.thread_time() - c
    if k >= 3:
      times.append(dt)
      cpu_times.append(dc)
      cast_times.append(lidar.last_raycast_s)
      returns.append(scan.n_returns)
      robot_hits.append(int(scan.hit_robot.sum()))
  ms = np.asarray(times) * 1e3
  median = float(np.median(ms))
  return {
    "n_frames": n_frames,
    "rays_per_frame": cfg.rays_per_frame,
    "ms_median": median,
    "ms_p99": float(np.percentile(ms, 99)),
    "cpu_ms_median": float(np.median(cpu_times) * 1e3),  # thread CPU time: robust to shared cores
    "raycast_ms_median": float(np.median(cast_times) * 1e3),
    "rays_per_s": cfg.rays_per_frame / (median / 1e3),
    "returns_per_frame": float(np.mean(returns)),
    "robot_returns_per_frame": float(np.mean(robot_hits)),
    "realtime_factor": cfg.frame_dt / (median / 1e3),
    "scene_build_s": build_s,
    "geoms": int(model.ngeom),
    "geom_groups": list(cfg.geom_groups),
  }

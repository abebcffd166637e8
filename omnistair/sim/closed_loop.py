"""Closed-loop sim2sim: the onboard controller (:mod:`omnistair.deploy`) drives the G1 in plain MuJoCo.

The physics is the policy's G1 (:mod:`omnistair.sim.g1_physics`: same MJCF, actuators, armature and
contacts as the mjlab task, gains from the policy metadata) at the training timestep (0.005 s), the
PD law recomputed by MuJoCo at every physics step from the latest joint command. The sensors are
those of :mod:`omnistair.sim`: the Mid-360 at 10 Hz (self-filtered, as on the robot) and DLIO-like
drifting odometry at 100 Hz. The controller is exactly the onboard code path: it gets robot states,
odometry samples and clouds (sensor frame, with the sensor's pose on the base from the joint
kinematics) and returns a joint command every 20 ms tick.

Per tick at time t (a multiple of the control period): odometry at t, the cloud at t (every 0.1 s),
the robot state at t, then the controller's tick and its command, then the physics to t + 0.02 with
an odometry sample half way. Lockstep by default (deterministic for a seed, as fast as the CPU
allows, fusion on the caller's thread); ``realtime`` sleeps so that simulated time keeps pace with the
wall clock and fuses on the fusion thread, as on the robot (not deterministic).

Start-up as on the robot: the first state puts the supervisor in damping, ``stand`` is requested at
the next tick (ramp to the default pose, 0.5 s here), ``walk`` at ``walk_at`` s (retried each tick
until the odometry and map are fresh), after which the scripted command plays. A fall (pelvis below
``fall_height`` above the terrain under it, or tilted beyond ``fall_tilt``) ends the run.

Maps: ``egau`` (rolling map + EGAU, the deployment), ``raw`` (rolling map, 0 in unmeasured cells) or
``gt`` (the ground truth around the true pose: perfect perception).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from omnistair.deploy.commands import CommandSegment, ScriptedCommand
from omnistair.deploy.controller import Controller, TickRecord, tilt_angle
from omnistair.deploy.messages import Cloud, OdometrySample
from omnistair.deploy.odometry import OdometryBuffer
from omnistair.deploy.perception import OnboardPerception, PolicyMap
from omnistair.deploy.policy import PolicyModel, PolicyRunner, open_policy
from omnistair.deploy.report import perception_json, percentiles, transitions_json
from omnistair.deploy.supervisor import WALKING, SupervisorCfg
from omnistair.perception.frames import FootFrame, quat_to_mat, yaw_from_quat
from omnistair.perception.recon_onnx import SHIPPED_MODEL, ReconRunner
from omnistair.sim.g1_physics import PhysicsG1, build_physics_model
from omnistair.terrain.ground_truth import ground_truth_map
from omnistair.terrain.heights import height_at
from omnistair.terrain.spec import TerrainSpec

MAP_MODES = ("egau", "raw", "gt")


@dataclass(frozen=True)
class ClosedLoopCfg:
  seconds: float = 10.0
  """Simulated time (s)."""
  maps: str = "egau"
  """Policy map: 'egau', 'raw' or 'gt' (see the module docstring)."""
  recon_model: str | None = None
  """Reconstruction ONNX for 'egau' (None: the shipped EGAU)."""
  start_xy: tuple[float, float] = (0.0, 0.0)
  start_yaw: float = 0.0
  walk_at: float = 0.6
  """When the walk request is made (s), after the supervisor's ramp (its ramp_s) to the default pose."""
  command: tuple[CommandSegment, ...] = (CommandSegment(1e9, 0.5),)
  """Velocity command segments from walk_at (base frame)."""
  seed: int = 0
  realtime: bool = False
  fall_height: float = 0.35
  """The robot fell when the pelvis is lower than this above the terrain under it (m)."""
  fall_tilt: float = math.radians(60.0)
  """... or tilted beyond this (rad; the task's fell_over limit)."""
  stop_on_fall: bool = True
  supervisor: SupervisorCfg = field(default_factory=lambda: SupervisorCfg(ramp_s=0.5))
  """The robot's supervisor with a 0.5 s ramp: the robot starts in the default pose, and the training gains
  alone do not hold the G1 up for long (mjlab's zero-action rollouts fall within ~1.5 s too)."""
  threads: int = 1
  """onnxruntime intra-op threads of the policy and EGAU (the bench's one core)."""
  providers: tuple[str, ...] | None = None
  """onnxruntime execution providers of the policy and EGAU, first available runs (None: the policy on the CPU,
  EGAU on CUDA when offered, else the CPU)."""


class GroundTruthMaps:
  """Map source with perfect perception: the terrain around the true pose, in the true foot frame."""

  def __init__(self, terrain: TerrainSpec, robot: PhysicsG1):
    self.terrain = terrain
    self.robot = robot

  def policy_map(self, t: float, frame: FootFrame, base_pos: np.ndarray) -> PolicyMap:
    t0 = time.perf_counter()
    pos, quat = self.robot.base_pose()
    true = FootFrame.from_base(pos, quat, support_z=float(self.robot.sole_positions()[:, 2].min()))
    h = ground_truth_map(self.terrain, true)
    return PolicyMap(h, 0.0, None, None, (time.perf_counter() - t0) * 1e3)

  def add_cloud(self, cloud: Cloud) -> str:
    return "ignored"  # the map is the terrain's

  def close(self) -> None:
    pass


@dataclass
class ClosedLoopRun:
  """What a run produced (:meth:`ClosedLoopSim.summary` turns it into the JSON)."""

  ticks: list[TickRecord] = field(default_factory=list)
  base_xy: list[np.ndarray] = field(default_factory=list)
  base_pose: list[np.ndarray] = field(default_factory=list)  # [x, y, z, yaw] per tick (true)
  fell_at: float | None = None
  fall_cause: str | None = None
  wall_s: float = 0.0


class ClosedLoopSim:
  """One robot, one terrain, one policy (its file, or its model opened once for many runs): the controller in
  the loop with the physics and sensors."""

  def __init__(self, policy: str | Path | PolicyModel, terrain: TerrainSpec, cfg: ClosedLoopCfg = ClosedLoopCfg()):
    from omnistair.sim.lidar import Mid360
    from omnistair.sim.odometry import DriftingOdometry

    if cfg.maps not in MAP_MODES:
      raise ValueError(f"maps must be one of {MAP_MODES}, got {cfg.maps!r}")
    self.cfg = cfg
    self.terrain = terrain
    policy_model = open_policy(policy, cfg.threads, cfg.providers)
    self.model = build_physics_model(policy_model.spec, terrain)
    self.robot = PhysicsG1(self.model)
    self.policy = PolicyRunner(policy_model, robot_joint_names=self.robot.joint_names)
    spec = self.policy.spec
    self.decimation = int(round(spec.control_dt / self.model.opt.timestep))
    off_dt = abs(self.decimation * self.model.opt.timestep - spec.control_dt) > 1e-9
    if self.decimation < 2 or self.decimation % 2 or off_dt:
      raise ValueError(f"control dt {spec.control_dt} is no even multiple of the physics dt {self.model.opt.timestep}")
    rng = np.random.default_rng(cfg.seed)
    self.lidar = Mid360(self.model, rng=rng)
    self.lidar_every = int(round(self.lidar.cfg.frame_dt / spec.control_dt))
    self.odometry = DriftingOdometry(rng=np.random.default_rng([cfg.seed, 1]))
    buffer = OdometryBuffer()
    if cfg.maps == "gt":
      self.maps = GroundTruthMaps(terrain, self.robot)
    else:
      recon = None
      if cfg.maps == "egau":
        recon = ReconRunner(cfg.recon_model if cfg.recon_model is not None else SHIPPED_MODEL, num_threads=cfg.threads,
                            providers=cfg.providers)
      self.maps = OnboardPerception(buffer, recon, asynchronous=cfg.realtime)
    self.command = ScriptedCommand(cfg.command, start=cfg.walk_at, ranges=spec.command.get("ranges"))
    self.controller = Controller(self.policy, self.maps, self.command, cfg.supervisor, odometry=buffer)
    self.robot.place(terrain, cfg.start_xy, cfg.start_yaw, self.policy.default_pose)

  def _odometry(self, t: float) -> None:
    pos, quat = self.robot.base_pose()
    est_pos, est_quat = self.odometry.update(t, pos, quat)
    self.controller.on_odometry(OdometrySample(t, est_pos, est_quat))

  def _cloud(self, t: float) -> None:
    scan = self.lidar.scan(self.robot.data, stamp=t)
    pos, quat = self.robot.base_pose()
    r_wb = quat_to_mat(quat)
    keep = ~np.asarray(scan.hit_robot, bool)  # the self-filter
    self.controller.on_cloud(Cloud(t, scan.points_sensor[keep], r_wb.T @ (scan.sensor_pos - pos),
                                   r_wb.T @ scan.sensor_mat))

  def _fallen(self) -> str | None:
    pos, quat = self.robot.base_pose()
    ground = float(height_at(self.terrain, np.array([pos[0]]), np.array([pos[1]]))[0])
    tilt = tilt_angle(quat)
    if pos[2] - ground < self.cfg.fall_height:
      return f"pelvis {pos[2] - ground:.2f} m above the terrain"
    if tilt > self.cfg.fall_tilt:
      return f"tilted {math.degrees(tilt):.0f} deg"
    return None

  def run(self, observer: Callable[[TickRecord, "ClosedLoopSim"], None] | None = None) -> ClosedLoopRun:
    """Simulate ``cfg.seconds``; ``observer`` is called after every tick (evaluation hooks)."""
    c = self.cfg
    dt = self.model.opt.timestep
    half = self.decimation // 2
    n_ticks = int(round(c.seconds / self.policy.spec.control_dt))
    out = ClosedLoopRun()
    ctl = self.controller
    wall0 = time.perf_counter()
    try:
      for k in range(n_ticks):
        t = k * self.policy.spec.control_dt
        self._odometry(t)
        if k % self.lidar_every == 0:
          self._cloud(t)
        ctl.on_state(self.robot.state())
        if k == 1:
          ctl.stand(t)
        if t >= c.walk_at and ctl.supervisor.mode not in WALKING:
          ctl.walk(t)
        rec = ctl.tick(t)
        if rec.command is not None:
          self.robot.apply(rec.command)
        out.ticks.append(rec)
        pos, quat = self.robot.base_pose()
        out.base_xy.append(pos[:2])
        out.base_pose.append(np.array([*pos, yaw_from_quat(quat)]))
        if observer is not None:
          observer(rec, self)
        fell = self._fallen()
        if fell is not None and out.fell_at is None:
          out.fell_at, out.fall_cause = t, fell
          if c.stop_on_fall:
            break
        self.robot.step(half)
        self._odometry(t + half * dt)
        self.robot.step(half)
        if c.realtime:
          lag = wall0 + t + self.policy.spec.control_dt - time.perf_counter()
          if lag > 0:
            time.sleep(lag)
    finally:
      self.maps.close()
    out.wall_s = time.perf_counter() - wall0
    return out

  def summary(self, run: ClosedLoopRun) -> dict:
    """The JSON of a run: ticks, falls, transitions, stage times (ms), deadline misses, distance."""
    ticks = run.ticks
    xy = np.asarray(run.base_xy) if run.base_xy else np.zeros((0, 2))
    walking = [r for r in ticks if r.mode in WALKING]
    sup = self.controller.supervisor
    res = {
      "policy": str(self.policy.path), "task": self.policy.spec.task, "terrain": self.terrain.name,
      "maps": self.cfg.maps, "seconds": self.cfg.seconds, "seed": self.cfg.seed, "realtime": self.cfg.realtime,
      "physics_dt": float(self.model.opt.timestep), "control_dt": self.policy.spec.control_dt,
      "ticks": len(ticks), "policy_ticks": len(walking), "simulated_s": len(ticks) * self.policy.spec.control_dt,
      "wall_s": run.wall_s, "falls": int(run.fell_at is not None), "fell_at": run.fell_at,
      "fall_cause": run.fall_cause,
      "transitions": transitions_json(sup.transitions),
      "faults": dict(sup.faults), "final_mode": sup.mode,
      "stage_ms": {"extraction": percentiles([r.extract_ms for r in ticks if r.policy_map is not None]),
                   "egau": percentiles([r.recon_ms for r in ticks
                                        if r.policy_map is not None and self.cfg.maps == "egau"]),
                   "policy": percentiles([r.policy_ms for r in walking]),
                   "tick": percentiles([r.total_ms for r in ticks])},
      "deadline_misses": int(sum(r.deadline_miss for r in ticks)),
      "distance_m": float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()) if len(xy) > 1 else 0.0,
      "displacement_m": float(np.linalg.norm(xy[-1] - xy[0])) if len(xy) > 1 else 0.0,
      "controller": dict(self.controller.stats),
    }
    if isinstance(self.maps, OnboardPerception):
      res["perception"] = perception_json(self.maps)
      res["recon_model"] = None if self.maps.recon is None else str(self.maps.recon.path)
    return res


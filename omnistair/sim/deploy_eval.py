"""The paper's safe-stepping evaluation with perception in the loop, and the tick-time benchmark.

:func:`evaluate` (``omnistair deploy eval``): Fig. 5 (a)'s cases -- forward, backward (0.7 m/s) and
lateral (0.5 m/s) walking, ascent and descent, one straight flight per riser height with a fixed
tread -- each a closed-loop run (:mod:`omnistair.sim.closed_loop`) per map source (``gt``, ``raw``,
``egau``). Footsteps are counted after ``settle_s`` from the walk request with ``loco eval``'s
hazard rule (:mod:`omnistair.sim.footsteps`); a run ends at its first fall. Reports per case the
steps, hazards, safe stepping rate, falls, the command after the policy's range clamp and the base's
path length / net displacement (m), per map source the totals and the velocity tracking (mean speed
along the commanded axis while walking).

:func:`bench_ticks` (``omnistair bench deploy``): the controller's tick (extraction + EGAU + policy,
onnxruntime on one thread) over simulated minutes, the G1 posed kinematically on a back-and-forth
walk over the first flight of the course (no falls, so every tick runs the policy); fusion runs on
the caller's thread between ticks and is timed apart (on the robot it has a thread of its own).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from omnistair import strict_json
from omnistair.deploy.commands import CommandSegment
from omnistair.deploy.controller import Controller
from omnistair.deploy.messages import Cloud, OdometrySample, RobotState
from omnistair.deploy.odometry import OdometryBuffer
from omnistair.deploy.perception import OnboardPerception
from omnistair.deploy.policy import PolicyModel, PolicyRunner, open_policy
from omnistair.deploy.report import percentiles
from omnistair.deploy.supervisor import DAMPING, HOLD, WALKING, SupervisorCfg
from omnistair.perception.frames import quat_to_mat, rpy_to_quat
from omnistair.perception.recon_onnx import ReconRunner
from omnistair.sim.closed_loop import ClosedLoopCfg, ClosedLoopSim
from omnistair.sim.footsteps import FootstepCounter
from omnistair.terrain.curriculum import CurriculumTerrainCfg, make_stairs
from omnistair.terrain.spec import TerrainSpec

DIRECTIONS = {"forward": (0.7, 0.0, 0.0), "backward": (-0.7, 0.0, math.pi), "lateral": (0.0, 0.5, -math.pi / 2)}
"""Commands of Fig. 5 (a) (vx, vy in the base frame, m/s) and the start heading that makes each walk along +x."""
FLIGHT_START = 1.0
"""x of the first riser (ascent) or of the top edge (descent); the robot starts at x = 0."""


@dataclass(frozen=True)
class EvalCfg:
  maps: tuple[str, ...] = ("gt", "raw", "egau")
  heights: tuple[float, ...] = (0.05, 0.10, 0.15, 0.20)
  tread: float = 0.3
  duration_s: float = 8.0
  """Simulated seconds per case after the walk request."""
  settle_s: float = 1.0
  """Footsteps count from this many seconds after the walk request."""
  recon_model: str | None = None
  seed: int = 0


def flight(riser: float, tread: float, descending: bool) -> TerrainSpec:
  """A straight flight along +x from x = FLIGHT_START (6 risers; the descent starts on its top landing)."""
  f = make_stairs(riser, tread, descending, CurriculumTerrainCfg(), origin=(FLIGHT_START, 0.0))
  return TerrainSpec((f,), name=f"{'descent' if descending else 'ascent'}_{riser:.3f}")


def run_case(policy: str | Path | PolicyModel, maps: str, riser: float, direction: str, descending: bool,
             cfg: EvalCfg) -> dict:
  """One closed-loop case: counts of footsteps, hazards, the fall and the walking speed."""
  vx, vy, yaw = DIRECTIONS[direction]
  terrain = flight(riser, cfg.tread, descending)
  lc = ClosedLoopCfg(seconds=0.6 + cfg.duration_s, maps=maps, recon_model=cfg.recon_model, start_yaw=yaw,
                     walk_at=0.6, command=(CommandSegment(1e9, vx, vy),), seed=cfg.seed)
  sim = ClosedLoopSim(policy, terrain, lc)
  counter = FootstepCounter(sim.model, terrain)
  axis = np.array([vx, vy, 0.0]) / math.hypot(vx, vy)
  speeds = []

  def observe(rec, s):
    walking = rec.mode in WALKING
    counter.update(s.robot.data, walking and rec.t >= lc.walk_at + cfg.settle_s)
    if walking:
      speeds.append(float(s.robot.base_lin_vel_b() @ axis))

  run = sim.run(observe)
  res = sim.summary(run)
  applied = [float(v) for v in sim.command(lc.walk_at)[:2]]  # after the policy's range clamp
  return {"steps": int(counter.steps.sum()), "hazards": int(counter.hazards.sum()),
          "riser_collisions": int(counter.riser.sum()), "edge_landings": int(counter.edge.sum()),
          "fell": int(run.fell_at is not None), "fell_at": run.fell_at, "policy_ticks": res["policy_ticks"],
          "mean_speed": float(np.mean(speeds)) if speeds else None, "command_speed": math.hypot(*applied),
          "command_applied": applied,
          "distance_m": res["distance_m"], "displacement_m": res["displacement_m"],
          "faults": res["faults"], "stage_ms": res["stage_ms"]}


def evaluate(policy: str | Path | PolicyModel, cfg: EvalCfg = EvalCfg(), out_dir: Path | None = None,
             progress: bool = False) -> dict:
  """Every (map source, direction, ascent/descent, riser) case, the policy opened once; the JSON of
  ``omnistair deploy eval``."""
  import sys

  policy = open_policy(policy)
  res: dict = {"policy": str(policy.path), "maps": list(cfg.maps), "heights": list(cfg.heights), "tread": cfg.tread,
               "duration_s": cfg.duration_s, "settle_s": cfg.settle_s, "seed": cfg.seed,
               "recon_model": cfg.recon_model, "safe_stepping": {}, "summary": {}, "velocity_tracking": {}}
  t0 = time.perf_counter()
  for m in cfg.maps:
    table, speeds = {}, []
    for d in DIRECTIONS:
      for kind in ("ascent", "descent"):
        rows = []
        for h in cfg.heights:
          c = run_case(policy, m, h, d, kind == "descent", cfg)
          rows.append({"height": h, "steps": c["steps"], "hazards": c["hazards"],
                       "riser_collisions": c["riser_collisions"], "edge_landings": c["edge_landings"],
                       "safe_rate": (1.0 - c["hazards"] / c["steps"]) if c["steps"] else None, "fell": c["fell"],
                       "fell_at": c["fell_at"], "mean_speed": c["mean_speed"], "command_speed": c["command_speed"],
                       "command_applied": c["command_applied"], "distance_m": c["distance_m"],
                       "displacement_m": c["displacement_m"]})
          if c["mean_speed"] is not None:
            speeds.append((c["mean_speed"], c["command_speed"]))
          if progress:
            print(f"deploy eval: {m} {d} {kind} {h:.3f} m: {c['steps']} steps, {c['hazards']} hazards, "
                  f"{'fell' if c['fell'] else 'no fall'} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
        table[f"{d}_{kind}"] = rows
    res["safe_stepping"][m] = table
    flat = [r for rows in table.values() for r in rows]
    steps, haz = sum(r["steps"] for r in flat), sum(r["hazards"] for r in flat)
    low = [r for r in flat if r["height"] <= 0.20 + 1e-9]
    s_low, h_low = sum(r["steps"] for r in low), sum(r["hazards"] for r in low)
    res["summary"][m] = {"cases": len(flat), "steps": steps, "hazards": haz,
                         "safe_rate": (1.0 - haz / steps) if steps else None,
                         "safe_rate_risers_le_0.20": (1.0 - h_low / s_low) if s_low else None,
                         "falls": sum(r["fell"] for r in flat)}
    res["velocity_tracking"][m] = {
      "mean_speed_ratio": float(np.mean([s / c for s, c in speeds])) if speeds else None,
      "rmse": float(np.sqrt(np.mean([(s - c) ** 2 for s, c in speeds]))) if speeds else None}
  res["wall_s"] = time.perf_counter() - t0
  if out_dir is not None:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "deploy_eval.json").write_text(strict_json.dumps(res, indent=2))
    from omnistair.viz import safe_stepping_figure

    safe_stepping_figure(out / "safe_stepping.png", res["safe_stepping"], DIRECTIONS)
  return res


# ------------------------------------------------------------------------------------------ bench
BENCH_LOOP = (CommandSegment(4.0, 0.6), CommandSegment(2.0), CommandSegment(4.0, -0.6), CommandSegment(2.0))
"""The bench's walk: forward up the first flight, stand, backward down to the start, stand; repeated."""


def bench_ticks(policy: str | Path | PolicyModel, terrain: TerrainSpec, recon_model: str, seconds: float, seed: int = 0,
                start_xy: tuple[float, float] = (0.2, 0.0)) -> dict:
  """Controller tick times over ``seconds`` simulated, the G1 posed kinematically on :data:`BENCH_LOOP`."""
  from omnistair.sim.lidar import Mid360
  from omnistair.sim.motion import Route, Segment, sample_route
  from omnistair.sim.odometry import DriftingOdometry
  from omnistair.sim.robot import KinematicG1, gait_base_height, gait_joint_pos
  from omnistair.sim.scene import build_scene
  from omnistair.terrain.heights import height_at

  model = build_scene(terrain)
  robot = KinematicG1(model)
  rng = np.random.default_rng(seed)
  lidar = Mid360(model, rng=rng)
  odom = DriftingOdometry(rng=np.random.default_rng([seed, 1]))
  runner = PolicyRunner(policy, robot_joint_names=tuple(robot.joint_names), num_threads=1)
  dt = runner.spec.control_dt
  buffer = OdometryBuffer()
  perception = OnboardPerception(buffer, ReconRunner(recon_model, num_threads=1))
  ctl = Controller(runner, perception, lambda t: np.zeros(3), SupervisorCfg(ramp_s=0.1), odometry=buffer)
  n_loop = int(math.ceil(seconds / sum(s.duration for s in BENCH_LOOP)))
  segs = tuple(Segment(s.duration, vx=s.vx, name="bench") for _ in range(n_loop) for s in BENCH_LOOP)
  samples = sample_route(Route(start_xy, 0.0, segs), dt)
  qadr = np.array([model.joint(n).qposadr[0] for n in robot.joint_names])
  lidar_every = int(round(lidar.cfg.frame_dt / dt))
  ticks, fuse_ms, minutes = [], [], []
  n = min(int(round(seconds / dt)), samples.t.shape[0])
  mem0 = None
  for k in range(n):
    t = k * dt
    stepping = bool(samples.stepping[k])
    v = samples.v_body[k]
    joints = gait_joint_pos(samples.phase[k] if stepping else 0.0, stride=0.22 * v[0] / 0.7,
                            lift=0.08 if stepping else 0.0)
    quat = rpy_to_quat(0.0, 0.0, float(samples.yaw[k]))
    xy = samples.xy[k]
    robot.set_state(np.array([xy[0], xy[1], 1.0]), quat, joints)
    soles = robot.sole_positions()
    base = np.array([xy[0], xy[1], float(height_at(terrain, soles[:, 0], soles[:, 1]).mean()) + gait_base_height()])
    robot.set_state(base, quat, joints)
    est_pos, est_quat = odom.update(t, base, quat)
    ctl.on_odometry(OdometrySample(t, est_pos, est_quat))
    if k % lidar_every == 0:
      scan = lidar.scan(robot.data, stamp=t)
      r_wb = quat_to_mat(quat)
      keep = ~np.asarray(scan.hit_robot, bool)
      t0 = time.perf_counter()
      ctl.on_cloud(Cloud(t, scan.points_sensor[keep], r_wb.T @ (scan.sensor_pos - base), r_wb.T @ scan.sensor_mat))
      fuse_ms.append((time.perf_counter() - t0) * 1e3)
    ctl.on_state(RobotState(t, robot.data.qpos[qadr].copy(), np.zeros(len(qadr)), quat, np.zeros(3)))
    if ctl.supervisor.mode == DAMPING:
      ctl.stand(t)
    elif ctl.supervisor.mode == HOLD:
      ctl.walk(t)
    rec = ctl.tick(t)
    ticks.append(rec)
    minutes.append(int(t // 60.0))
    if k == int(round(10.0 / dt)):
      mem0 = perception.map.memory_bytes()
  perception.close()
  walking = [r for r in ticks if r.mode in WALKING]
  mins = np.asarray(minutes)

  def p99(minute: int) -> float | None:
    sel = [r.total_ms for r, mm in zip(ticks, mins) if mm == minute and r.mode in WALKING]
    return float(np.percentile(sel, 99)) if sel else None

  return {
    "recon_model": recon_model, "simulated_s": n * dt, "ticks": len(ticks), "policy_ticks": len(walking),
    "tick_ms": percentiles([r.total_ms for r in walking]),
    "stage_ms": {"extraction": percentiles([r.extract_ms for r in walking]),
                 "egau": percentiles([r.recon_ms for r in walking]),
                 "policy": percentiles([r.policy_ms for r in walking])},
    "fusion_ms": percentiles(fuse_ms),
    "deadline_misses": int(sum(r.deadline_miss for r in walking)),
    "first_minute_p99": p99(0), "last_minute_p99": p99(int(mins[-1])) if len(mins) else None,
    "map_bytes_at_10s": mem0, "map_bytes_at_end": perception.map.memory_bytes(),
    "faults": dict(ctl.supervisor.faults), "transitions": len(ctl.supervisor.transitions),
  }

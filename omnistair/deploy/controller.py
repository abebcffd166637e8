"""One control tick of the onboard controller: supervisor, perception, policy -> joint command.

The robot side (or the simulation) pushes readings as they arrive -- :meth:`Controller.on_state`,
:meth:`~Controller.on_odometry`, :meth:`~Controller.on_cloud` -- and calls :meth:`Controller.tick`
every ``control_dt`` (the policy's, 20 ms) to get the joint command to send. A tick:

1. health: ages of the newest robot state, odometry and map, body tilt, NaN/inf in any of them;
2. the foot frame of the newest odometry pose, its support z from the sole kinematics;
3. the policy map (rolling map extraction, EGAU), every tick whatever the mode, so it is warm when
   walking starts and its cost is measured at every tick;
4. the supervisor's mode (:mod:`omnistair.deploy.supervisor`); in ``policy`` the policy runs, and a
   non-finite action or a joint target outside its limits is a fault before anything is sent;
5. the joint command of the mode, and the tick's record (mode, stage times, deadline miss).

Nothing raised inside a tick escapes it: an exception is a fault (``error``) and the command is
damping.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from omnistair.deploy.kinematics import SiteKinematics
from omnistair.deploy.messages import Cloud, JointCommand, OdometrySample, RobotState
from omnistair.deploy.odometry import OdometryBuffer
from omnistair.deploy.perception import OnboardPerception, PolicyMap
from omnistair.deploy.policy import PolicyRunner
from omnistair.deploy.supervisor import (DAMPING, HOLD, POLICY_HALT, RAMP, STAND, WAIT, WALKING, Health,
                                         Supervisor, SupervisorCfg)
from omnistair.perception.frames import FootFrame, quat_to_mat


class MapSource(Protocol):
  """Where the policy's map comes from: the onboard perception, or (in simulation) the ground truth."""

  def policy_map(self, t: float, frame: FootFrame, base_pos: np.ndarray) -> PolicyMap: ...

  def add_cloud(self, cloud: Cloud) -> str:
    """Take one cloud; what became of it ('fused', 'queued', ..., 'ignored' by a source without clouds)."""
    ...

  def close(self) -> None:
    """Stop what the source runs (the fusion thread)."""
    ...


@dataclass(frozen=True)
class TickRecord:
  """What one tick did."""

  t: float
  mode: str
  command: JointCommand | None
  frame: FootFrame | None
  policy_map: PolicyMap | None
  extract_ms: float
  recon_ms: float
  policy_ms: float
  total_ms: float
  deadline_miss: bool
  velocity_command: np.ndarray = field(default_factory=lambda: np.zeros(3))


def tilt_angle(quat: np.ndarray) -> float:
  """Angle (rad) between the body z axis of a (w, x, y, z) orientation and the vertical."""
  return float(math.acos(max(-1.0, min(1.0, float(quat_to_mat(quat)[2, 2])))))


def _finite(*arrays) -> bool:
  return all(np.isfinite(np.asarray(a, np.float64)).all() for a in arrays)


class Controller:
  """The 50 Hz loop body: push readings, call :meth:`tick` every ``policy.spec.control_dt``."""

  def __init__(self, policy: PolicyRunner, maps: MapSource, command: Callable[[float], np.ndarray],
               cfg: SupervisorCfg = SupervisorCfg(), odometry: OdometryBuffer | None = None):
    self.policy = policy
    self.maps = maps
    self.command_source = command
    if odometry is None:  # the onboard perception's own buffer: the poses of its clouds are those of the tick
      odometry = maps.odometry if isinstance(maps, OnboardPerception) else OdometryBuffer()
    self.odometry = odometry
    self.supervisor = Supervisor(cfg)
    self.kinematics = SiteKinematics(policy.spec.kinematics, policy.spec.joint_names, str(policy.path))
    self.control_dt = policy.spec.control_dt
    self._limits = policy.joints.to_robot(policy.spec.target_limits())  # [J, 2] robot order
    self._names = policy.joints.robot_names
    self.state: RobotState | None = None
    self._ramp_start: np.ndarray | None = None
    self._prev_mode = WAIT
    self._last_map_age: float | None = None
    self.stats = {"ticks": 0, "policy_steps": 0, "deadline_misses": 0, "errors": 0, "bad_states": 0}
    self.last_error: str | None = None

  # ---------------------------------------------------------------- inputs
  def on_state(self, state: RobotState) -> None:
    """The newest low-level state (kept as is; checked at the next tick)."""
    self.state = state

  def on_odometry(self, sample: OdometrySample) -> None:
    self.odometry.add(sample.t, sample.pos, sample.quat)

  def on_cloud(self, cloud: Cloud) -> str:
    return self.maps.add_cloud(cloud)

  def stand(self, t: float) -> bool:
    """Operator: ramp from the current pose to the default pose (from damping)."""
    if self.state is None or not self.supervisor.stand(t):
      return False
    self._ramp_start = np.asarray(self.state.joint_pos, np.float64).copy()
    return True

  def walk(self, t: float) -> bool:
    return self.supervisor.walk(t, self._health(t, self._last_map_age))

  # ---------------------------------------------------------------- tick
  def _health(self, t: float, map_age: float | None) -> Health:
    s = self.state
    h = Health(state_age=None if s is None else float(t - s.t))
    nt = self.odometry.newest_t
    h.odom_age = None if nt is None else float(t - nt)
    h.map_age = map_age
    if s is not None:
      if not _finite(s.t, s.joint_pos, s.joint_vel, s.base_quat, s.gyro) or np.linalg.norm(s.base_quat) < 1e-6:
        h.nonfinite = "robot state"
      else:
        h.tilt = tilt_angle(s.base_quat)
    return h

  def _frame(self, t: float) -> tuple[FootFrame, np.ndarray] | None:
    s = self.state
    newest = self.odometry.newest()
    if s is None or newest is None:
      return None
    pose = self.odometry.pose_at(t) if t < newest[0] else None
    pos, quat = pose if pose is not None else (newest[1], newest[2])
    q = self.policy.joints.to_policy(s.joint_pos)
    support = self.kinematics.lowest_site_z(pos, quat, q)
    return FootFrame.from_base(pos, quat, support_z=support), pos

  def _pd(self, q: np.ndarray) -> JointCommand:
    n = len(q)
    return JointCommand(np.asarray(q, np.float64), np.zeros(n), self.policy.stiffness, self.policy.damping, np.zeros(n))

  def _violation(self, targets: np.ndarray) -> str | None:
    bad = np.flatnonzero((targets < self._limits[:, 0]) | (targets > self._limits[:, 1]))
    if bad.size == 0:
      return None
    i = int(bad[0])
    return (f"{self._names[i]} target {targets[i]:.3f} rad outside [{self._limits[i, 0]:.3f}, "
            f"{self._limits[i, 1]:.3f}]" + (f" (+{bad.size - 1} more joints)" if bad.size > 1 else ""))

  def tick(self, t: float) -> TickRecord:
    """One control tick at time t: the command to send now (None while waiting for the robot state)."""
    t_start = time.perf_counter()
    self.stats["ticks"] += 1
    sup = self.supervisor
    pm: PolicyMap | None = None
    frame = None
    policy_ms = 0.0
    cmd_v = np.zeros(3)
    try:
      fb = None
      if self.state is not None and _finite(self.state.joint_pos, self.state.base_quat):
        fb = self._frame(t)
      if fb is not None:
        frame, base_pos = fb
        pm = self.maps.policy_map(t, frame, base_pos)
      self._last_map_age = pm.age if pm is not None else None
      h = self._health(t, self._last_map_age)
      if h.nonfinite is None and pm is not None and not _finite(pm.height):
        h.nonfinite = "map"
      mode = sup.update(t, h)
      if mode in WALKING and self._prev_mode not in WALKING:
        self.policy.reset()
      if mode in WALKING:
        s = self.state
        cmd_v = np.zeros(3) if mode == POLICY_HALT else np.asarray(self.command_source(t), np.float64)
        t0 = time.perf_counter()
        out = self.policy.step(self.policy.inputs(s.joint_pos, s.joint_vel, s.base_quat, s.gyro, cmd_v, pm.height))
        policy_ms = (time.perf_counter() - t0) * 1e3
        self.stats["policy_steps"] += 1
        if not _finite(out.action, out.targets):
          h.nonfinite = "policy action"
        else:
          h.target_violation = self._violation(out.targets)
        if h.nonfinite is not None or h.target_violation is not None:
          mode = sup.update(t, h)
        command = self._pd(out.targets) if mode in WALKING else None
      else:
        command = None
      if mode == RAMP:
        if self._ramp_start is None:
          self._ramp_start = np.asarray(self.state.joint_pos, np.float64).copy()
        f = sup.ramp_fraction(t)
        command = self._pd(self._ramp_start + f * (self.policy.default_pose - self._ramp_start))
      elif mode in (HOLD, STAND):
        command = self._pd(self.policy.default_pose)
      elif mode == DAMPING or (mode in WALKING and command is None):
        command = JointCommand.damping(len(self._names), sup.cfg.damping_kd)
      elif mode == WAIT:
        command = None
    except Exception as e:  # never let the 50 Hz path die: a fault, then damping
      self.stats["errors"] += 1
      self.last_error = f"{type(e).__name__}: {e}"
      sup.damp(t, f"fault error: {self.last_error}")
      sup.faults["error"] = sup.faults.get("error", 0) + 1
      mode = sup.mode
      command = None if mode == WAIT else JointCommand.damping(len(self._names), sup.cfg.damping_kd)
    self._prev_mode = mode
    total_ms = (time.perf_counter() - t_start) * 1e3
    miss = total_ms > self.control_dt * 1e3
    self.stats["deadline_misses"] += int(miss)
    return TickRecord(t, mode, command, frame, pm, pm.extract_ms if pm else 0.0, pm.recon_ms if pm else 0.0,
                      policy_ms, total_ms, miss, cmd_v)

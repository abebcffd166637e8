"""The gantry the simulated G1 hangs on while the controller starts, as the real robot does: a
spring-damper on the pelvis pose holding it at its start pose, released ``release_s`` after the first
command with stiffness (:mod:`omnistair.sim.dds_bridge`)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from omnistair.sim.g1_physics import PhysicsG1


@dataclass(frozen=True)
class GantryCfg:
  """The spring-damper holding the pelvis at its start pose until released."""

  kp_pos: float = 8000.0  # N/m
  kd_pos: float = 800.0  # N s/m
  kp_rot: float = 800.0  # N m/rad
  kd_rot: float = 80.0  # N m s/rad


class Gantry:
  """Holds ``robot``'s pelvis at its pose of now; ``release_s`` 0: no gantry (released at 0)."""

  def __init__(self, robot: PhysicsG1, cfg: GantryCfg, release_s: float):
    self.robot = robot
    self.cfg = cfg
    self.release_s = float(release_s)
    self.pose = robot.base_pose()
    self.released_at: float | None = None if release_s > 0 else 0.0
    """Simulated time of the release (None: still holding)."""

  def update(self, t: float, first_stiff_t: float | None) -> None:
    """The gantry's force and torque on the pelvis at time t, or its release (``first_stiff_t``: the time
    of the first command with stiffness, None before it)."""
    if self.released_at is not None:
      return
    r, g = self.robot, self.cfg
    if first_stiff_t is not None and t >= first_stiff_t + self.release_s:
      r.set_base_wrench(np.zeros(3), np.zeros(3))
      self.released_at = t
      return
    p0, q0 = self.pose
    pos, quat = r.base_pose()
    err = np.zeros(3)
    mujoco.mju_subQuat(err, q0, quat)  # rotation from quat to q0, in quat's (body) frame
    v, w_body = r.base_velocity()
    r.set_base_wrench(g.kp_pos * (p0 - pos) - g.kd_pos * v, r.base_rotation() @ (g.kp_rot * err - g.kd_rot * w_body))

"""The controller's tick: modes to commands, faults to damping before anything unsafe is sent, and the
onboard perception fusing each cloud at its own stamp's pose."""

import time

import numpy as np
import pytest

from g1_policy import write_policy
from omnistair.deploy.controller import Controller
from omnistair.deploy.messages import Cloud, OdometrySample, RobotState
from omnistair.deploy.odometry import OdometryBuffer
from omnistair.deploy.perception import OnboardPerception, PolicyMap
from omnistair.deploy.policy import PolicyRunner
from omnistair.deploy.supervisor import DAMPING, HOLD, POLICY, RAMP, WAIT, SupervisorCfg
from omnistair.perception.frames import FootFrame

J = 29
UP = np.array([1.0, 0.0, 0.0, 0.0])


class FlatMaps:
  """A map source: flat ground, always fresh (``fail``: raise; ``sleep``: take that long)."""

  def __init__(self):
    self.fail = False
    self.sleep = 0.0
    self.frames = []

  def policy_map(self, t, frame, base_pos):
    if self.fail:
      raise RuntimeError("map source broke")
    time.sleep(self.sleep)
    self.frames.append(frame)
    return PolicyMap(np.zeros((28, 20), np.float32), 0.05)

  def add_cloud(self, cloud):
    return "ignored"

  def close(self):
    pass


def make(tmp_path, weight=None, **cfg):
  runner = PolicyRunner(write_policy(tmp_path / "p.onnx", weight=weight))
  maps = FlatMaps()
  ctl = Controller(runner, maps, lambda t: np.array([0.5, 0.0, 0.0]), SupervisorCfg(ramp_s=0.1, **cfg))
  return ctl, maps


def feed(ctl, t, q=None, quat=UP):
  q = ctl.policy.default_pose if q is None else q
  ctl.on_state(RobotState(t, np.asarray(q, float), np.zeros(J), np.asarray(quat, float), np.zeros(3)))
  ctl.on_odometry(OdometrySample(t, np.array([1.0, 2.0, 0.78]), UP))


def run_to_policy(ctl, q0):
  rec = ctl.tick(0.0)
  assert rec.mode == WAIT and rec.command is None
  feed(ctl, 0.02, q0)
  rec = ctl.tick(0.02)
  assert rec.mode == DAMPING and not rec.command.kp.any() and (rec.command.kd == 3.0).all()
  assert ctl.stand(0.03)
  t = 0.04
  while ctl.supervisor.mode != HOLD:
    feed(ctl, t, q0)
    rec = ctl.tick(t)
    t += 0.02
  assert ctl.walk(t)
  feed(ctl, t)
  return ctl.tick(t), t


def test_start_up_ramp_hold_and_policy(tmp_path):
  ctl, maps = make(tmp_path)
  q0 = np.zeros(J)
  feed(ctl, 0.02, q0)
  ctl.tick(0.02)
  ctl.stand(0.02)
  feed(ctl, 0.04, q0)
  rec = ctl.tick(0.04)
  assert rec.mode == RAMP
  np.testing.assert_allclose(rec.command.q, 0.2 * ctl.policy.default_pose)  # from the pose at the request
  feed(ctl, 0.07, q0)
  rec = ctl.tick(0.07)
  np.testing.assert_allclose(rec.command.q, 0.5 * ctl.policy.default_pose)  # half way after 0.05 of 0.1 s
  np.testing.assert_allclose(rec.command.kp, ctl.policy.stiffness)
  feed(ctl, 0.2, q0)
  assert ctl.tick(0.2).mode == HOLD
  assert ctl.walk(0.2)
  feed(ctl, 0.22)
  rec = ctl.tick(0.22)
  assert rec.mode == POLICY and ctl.stats["policy_steps"] == 1
  np.testing.assert_allclose(rec.command.q, ctl.policy.default_pose)  # zero weights: zero action
  np.testing.assert_array_equal(rec.velocity_command, [0.5, 0, 0])
  # the foot frame: the odometry pose, support z from the sole kinematics at the default pose
  f = maps.frames[-1]
  assert (f.x, f.y, f.yaw) == (1.0, 2.0, 0.0) and f.z == pytest.approx(0.78 - 0.7585, abs=1e-3)


def test_nan_in_state_is_damping(tmp_path):
  ctl, _ = make(tmp_path)
  _, t = run_to_policy(ctl, np.zeros(J))
  q = ctl.policy.default_pose.copy()
  q[3] = np.nan
  feed(ctl, t + 0.02, q)
  rec = ctl.tick(t + 0.02)
  assert rec.mode == DAMPING and not rec.command.kp.any()
  assert ctl.supervisor.faults == {"nonfinite": 1}


def test_stale_state_is_damping(tmp_path):
  ctl, _ = make(tmp_path)
  _, t = run_to_policy(ctl, np.zeros(J))
  rec = ctl.tick(t + 0.05)  # no new state for 50 ms
  assert rec.mode == DAMPING and ctl.supervisor.faults == {"state_stale": 1}


def test_target_outside_limits_is_never_sent(tmp_path):
  w = np.zeros((96, J), np.float32)
  w[6, :] = 100.0  # action = 100 * vx: targets far beyond every joint's range
  ctl, _ = make(tmp_path, weight=w)
  rec, _ = run_to_policy(ctl, np.zeros(J))
  assert rec.mode == DAMPING and not rec.command.kp.any()
  assert "target" in ctl.supervisor.transitions[-1].cause and ctl.supervisor.faults == {"joint_target": 1}


def test_exception_in_the_tick_is_a_fault_not_a_crash(tmp_path):
  ctl, maps = make(tmp_path)
  _, t = run_to_policy(ctl, np.zeros(J))
  maps.fail = True
  feed(ctl, t + 0.02)
  rec = ctl.tick(t + 0.02)
  assert rec.mode == DAMPING and not rec.command.kp.any()
  assert ctl.stats["errors"] == 1 and "map source broke" in ctl.last_error
  assert ctl.supervisor.transitions[-1].cause == "fault error: RuntimeError: map source broke"


def test_deadline_miss_is_counted(tmp_path):
  ctl, maps = make(tmp_path)
  feed(ctl, 0.0)
  maps.sleep = 0.025
  rec = ctl.tick(0.0)
  assert rec.deadline_miss and rec.total_ms > 20.0 and ctl.stats["deadline_misses"] == 1


def _step_cloud(x_edge: float, n: int = 40000) -> np.ndarray:
  """World points: ground at z = 0 before x_edge, a 0.15 m step after it, around the origin."""
  rng = np.random.default_rng(0)
  xy = rng.uniform(-1.2, 1.2, (n, 2))
  z = np.where(xy[:, 0] >= x_edge, 0.15, 0.0)
  return np.column_stack([xy, z])


def test_cloud_is_fused_at_its_stamps_pose():
  odo = OdometryBuffer()
  p = OnboardPerception(odo)
  # the base moves along +x at 1 m/s; odometry at 100 Hz from t = 0 to 0.1
  for k in range(11):
    odo.add(0.01 * k, [0.01 * k, 0.0, 0.78], UP)
  # a cloud stamped t = 0.03, in a sensor 1 m above the base, identity rotation: world = base(0.03) + sensor offset
  world = _step_cloud(0.3)
  base_at_stamp = np.array([0.03, 0.0, 0.78])
  sensor_b = np.array([0.0, 0.0, 1.0])
  pts_sensor = world - base_at_stamp - sensor_b
  assert p.add_cloud(Cloud(0.03, pts_sensor, sensor_b, np.eye(3))) == "fused"
  pm = p.policy_map(0.03, FootFrame(0.0, 0.0, 0.0, 0.0), np.array([0.0, 0.0, 0.78]))
  x = -0.7 + 0.05 * (np.arange(28) + 0.5)
  col = pm.height[:, 10]
  ok = ~pm.local.invalid[:, 10]
  # cells wholly before the edge read 0, wholly after 0.15: the edge stayed at x = 0.3
  assert np.all(np.abs(col[ok & (x < 0.27)]) < 0.03) and np.all(np.abs(col[ok & (x > 0.33)] - 0.15) < 0.03)
  assert pm.age == pytest.approx(0.0)
  assert p.add_cloud(Cloud(0.5, pts_sensor, sensor_b, np.eye(3))) == "no_pose"  # beyond the odometry
  assert p.add_cloud(Cloud(0.06, pts_sensor[:, :2], sensor_b, np.eye(3))) == "bad_cloud"
  assert p.stats["clouds_without_pose"] == 1 and p.stats["bad_clouds"] == 1


def test_nan_odometry_is_dropped_then_stale_is_damping(tmp_path):
  ctl, _ = make(tmp_path)
  _, t = run_to_policy(ctl, np.zeros(J))
  for k in range(1, 7):  # 120 ms of NaN odometry: every sample dropped and counted
    tk = t + 0.02 * k
    ctl.on_state(RobotState(tk, ctl.policy.default_pose, np.zeros(J), UP, np.zeros(3)))
    ctl.on_odometry(OdometrySample(tk, np.array([np.nan, 0.0, 0.78]), UP))
    rec = ctl.tick(tk)
  assert ctl.odometry.stats["dropped_nonfinite"] == 6
  assert rec.mode == DAMPING and ctl.supervisor.faults == {"odom_stale": 1}

"""The supervisor's modes and every fault of the onboard controller, one test each."""

import math

import pytest

from omnistair.deploy.supervisor import (DAMPING, HOLD, POLICY, POLICY_HALT, RAMP, STAND, WAIT, Health,
                                         Supervisor, SupervisorCfg)

OK = dict(state_age=0.005, odom_age=0.01, map_age=0.05)


def walking(cfg=SupervisorCfg()) -> Supervisor:
  """A supervisor brought up to ``policy`` at t = 3.0 through every start-up mode."""
  s = Supervisor(cfg)
  assert s.update(0.0, Health(state_age=None)) == WAIT  # nothing yet
  assert s.update(0.02, Health(**OK)) == DAMPING
  assert s.stand(0.04) and s.mode == RAMP
  assert s.update(1.0, Health(**OK)) == RAMP and s.ramp_fraction(1.0) == pytest.approx(0.96 / cfg.ramp_s)
  assert s.update(0.04 + cfg.ramp_s, Health(**OK)) == HOLD
  assert s.walk(3.0, Health(**OK)) and s.mode == POLICY
  return s


def test_start_up_sequence_is_logged_with_causes():
  s = walking()
  assert [(t.src, t.dst) for t in s.transitions] == [(WAIT, DAMPING), (DAMPING, RAMP), (RAMP, HOLD), (HOLD, POLICY)]
  assert [t.cause for t in s.transitions] == ["robot state received", "stand requested", "ramp done (2.5 s)",
                                              "walk requested"]
  assert s.faults == {}


def test_requests_out_of_turn_are_refused():
  s = Supervisor()
  assert not s.stand(0.0)  # waiting for the robot
  s.update(0.0, Health(**OK))
  assert not s.walk(0.1, Health(**OK))  # damping: stand first
  s.stand(0.1)
  s.update(2.7, Health(**OK))
  assert not s.walk(2.8, Health(state_age=0.005, odom_age=0.5, map_age=0.05))  # no fresh odometry
  assert not s.walk(2.8, Health(state_age=0.005, odom_age=0.01, map_age=None))  # no map yet
  assert s.mode == HOLD


def test_fault_robot_state_stale():
  s = walking()
  assert s.update(3.02, Health(state_age=0.021, odom_age=0.01, map_age=0.05)) == DAMPING
  assert s.transitions[-1].cause == "fault state_stale: robot state 21.0 ms old (limit 20 ms)"
  assert s.faults == {"state_stale": 1}


def test_fault_state_stale_also_in_hold():
  s = walking()
  s.damp(3.1)
  s.stand(3.2)
  assert s.update(3.3, Health(state_age=0.5)) == DAMPING  # ramping needs the robot state too


def test_fault_odometry_stale():
  s = walking()
  assert s.update(3.02, Health(state_age=0.005, odom_age=0.101, map_age=0.05)) == DAMPING
  assert s.transitions[-1].cause.startswith("fault odom_stale: odometry 101 ms old")


def test_odometry_not_needed_to_stand():
  s = Supervisor()
  s.update(0.0, Health(**OK))
  s.stand(0.0)
  assert s.update(1.0, Health(state_age=0.005, odom_age=None, map_age=None)) == RAMP


def test_map_stale_zero_command_then_fresh_again():
  s = walking()
  assert s.update(3.02, Health(state_age=0.005, odom_age=0.01, map_age=0.31)) == POLICY_HALT
  assert "zero velocity command" in s.transitions[-1].cause
  assert s.update(3.04, Health(state_age=0.005, odom_age=0.01, map_age=0.1)) == POLICY
  assert s.transitions[-1].cause.startswith("map fresh again")


def test_map_lost_stand_then_damping():
  s = walking()
  s.update(3.02, Health(state_age=0.005, odom_age=0.01, map_age=0.5))
  assert s.update(3.5, Health(state_age=0.005, odom_age=0.01, map_age=1.01)) == STAND
  assert s.update(5.4, Health(state_age=0.005, odom_age=0.01, map_age=2.9)) == STAND
  assert s.update(5.5, Health(state_age=0.005, odom_age=0.01, map_age=3.0)) == DAMPING
  assert s.transitions[-1].cause == "stood 2.0 s without a map"


def test_fault_tilt():
  s = walking()
  assert s.update(3.02, Health(**OK, tilt=math.radians(49))) == POLICY
  assert s.update(3.04, Health(**OK, tilt=math.radians(51))) == DAMPING
  assert s.transitions[-1].cause == "fault tilt: body tilt 51.0 deg (limit 50.0)"


def test_fault_nan():
  s = walking()
  assert s.update(3.02, Health(**OK, nonfinite="map")) == DAMPING
  assert s.transitions[-1].cause == "fault nonfinite: NaN/inf in map"
  s2 = walking()
  assert s2.update(3.02, Health(**OK, tilt=math.nan)) == DAMPING  # a NaN tilt is no pass


def test_fault_joint_target_outside_limits():
  s = walking()
  assert s.update(3.02, Health(**OK, target_violation="left_knee_joint target 3.4 rad")) == DAMPING
  assert s.transitions[-1].cause == "fault joint_target: left_knee_joint target 3.4 rad"


def test_damping_stays_until_stand_is_requested():
  s = walking()
  s.update(3.02, Health(**OK, tilt=1.5))
  assert s.update(3.04, Health(**OK)) == DAMPING  # healthy again, still damping
  assert s.stand(3.06) and s.mode == RAMP


def test_thresholds_come_from_the_config():
  s = walking(SupervisorCfg(state_timeout_s=0.05, ramp_s=2.0))
  assert s.update(3.02, Health(state_age=0.04, odom_age=0.01, map_age=0.05)) == POLICY

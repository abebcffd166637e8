"""The simulated G1 on DDS, piece by piece: its fault schedule, its gantry, and the PhysicsG1 readings it sends."""

import sys
from pathlib import Path

import numpy as np
import pytest

from omnistair.sim.bridge_faults import FaultSchedule, parse_faults
from omnistair.sim.g1_physics import PhysicsG1, build_physics_model
from omnistair.sim.gantry import Gantry, GantryCfg
from omnistair.terrain.spec import TerrainSpec

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "deploy"))  # the synthetic G1 policy
from g1_policy import write_policy  # noqa: E402


def test_faults_parse_and_play_in_time_order():
  assert parse_faults(["nan-cloud@6", "stop-odometry@2.5"]) == (("nan-cloud", 6.0), ("stop-odometry", 2.5))
  for bad in ("nan-cloud", "nope@1", "huge-cloud@-1", "huge-cloud@inf"):
    with pytest.raises(ValueError, match="NAME@SECONDS"):
      parse_faults([bad])
  f = FaultSchedule(parse_faults(["huge-cloud@2", "corrupt-lowstate@1", "nan-cloud@2", "stop-odometry@3"]))
  f.advance(0.5)
  assert f.odometry_on and not f.corrupt_state(0.5, 2) and f.next_cloud() is None
  f.advance(1.0)  # corrupt from 1.0 until 2.0, every other (even) step
  assert f.corrupt_state(1.5, 4) and not f.corrupt_state(1.5, 5) and not f.corrupt_state(2.0, 6)
  f.advance(2.0)
  assert f.next_cloud() == "huge-cloud"
  f.cloud_taken()
  assert f.next_cloud() == "nan-cloud"
  f.cloud_taken()
  f.cloud_taken()  # nothing left: no error
  assert f.next_cloud() is None and f.odometry_on
  f.advance(3.0)
  assert not f.odometry_on


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
  from omnistair.deploy.policy import PolicyModel

  spec = PolicyModel(write_policy(tmp_path_factory.mktemp("p") / "p.onnx")).spec
  return PhysicsG1(build_physics_model(spec, TerrainSpec((), name="flat")))


def test_gantry_pulls_back_to_its_pose_and_lets_go(robot):
  robot.reset(np.array([0.0, 0.0, 1.0]), np.array([1.0, 0, 0, 0]), None)
  g = Gantry(robot, GantryCfg(kp_pos=100.0, kd_pos=0.0, kp_rot=0.0, kd_rot=0.0), release_s=1.0)
  robot.data.qpos[2] = 0.9  # 10 cm below the start pose, at rest
  g.update(0.0, None)
  f = robot.data.xfrc_applied[robot.model.body("pelvis").id]
  np.testing.assert_allclose(f[:3], [0.0, 0.0, 100.0 * 0.1], atol=1e-12)  # kp * 0.1 m up
  np.testing.assert_allclose(f[3:], 0.0, atol=1e-12)
  g.update(1.4, 0.5)  # stiffness at 0.5 s: still held until 1.5 s
  assert g.released_at is None
  g.update(1.5, 0.5)
  assert g.released_at == 1.5 and not robot.data.xfrc_applied.any()
  assert Gantry(robot, GantryCfg(), release_s=0.0).released_at == 0.0  # no gantry


def test_readings_of_the_free_joint_and_the_actuators(robot):
  robot.reset(np.array([0.0, 0.0, 1.5]), np.array([1.0, 0, 0, 0]), None)
  robot.data.qvel[:6] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
  v, w = robot.base_velocity()
  assert v.tolist() == [0.1, 0.2, 0.3] and w.tolist() == [0.4, 0.5, 0.6]
  np.testing.assert_allclose(robot.base_rotation(), np.eye(3), atol=1e-12)
  xmat = robot.data.xmat.copy()
  robot.step(1, forward=False)  # the kinematics are those of the state the step started from
  np.testing.assert_array_equal(robot.data.xmat, xmat)
  assert robot.joint_torques().shape == (len(robot.joint_names),)

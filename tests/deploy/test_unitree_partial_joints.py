"""A unitree_rl_lab policy of fewer joints than the G1 (Unitree's 23-DoF policies): the motors it does not drive
are held at 0 rad with the YAML's per-motor gain; its joint observations and actions cover its own joints only.
The folder is Unitree's 29-DoF example cut to 23 joints (waist roll/pitch and the wrists' pitch/yaw held), with a
linear ONNX of known weights."""

import shutil
from pathlib import Path

import numpy as np
import onnx
import pytest
import yaml
from onnx import TensorProto, helper, numpy_helper

from omnistair.deploy.motors import G1_JOINTS
from omnistair.deploy.policy import PolicyModel, PolicyRunner

EXAMPLE = Path(__file__).resolve().parents[2] / "omnistair/assets/policies/unitree_rl_lab_g1_velocity"
HELD_MOTORS = (13, 14, 20, 21, 27, 28)


def _linear_onnx(path: Path, d: int, j: int, bias: np.ndarray) -> None:
  w = np.zeros((d, j), np.float32)
  nodes = [helper.make_node("MatMul", ["obs", "W"], ["lin"]), helper.make_node("Add", ["lin", "b"], ["actions"])]
  graph = helper.make_graph(nodes, "policy", [helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, d])],
                            [helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, j])],
                            [numpy_helper.from_array(w, "W"), numpy_helper.from_array(bias.astype(np.float32), "b")])
  model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
  model.ir_version = 9
  onnx.save(model, str(path))


@pytest.fixture
def folder_23(tmp_path):
  d = tmp_path / "g1_23dof"
  shutil.copytree(EXAMPLE, d)
  doc = yaml.load((d / "params/deploy.yaml").read_text(), Loader=yaml.UnsafeLoader)
  keep = [i for i, m in enumerate(doc["joint_ids_map"]) if m not in HELD_MOTORS]
  assert len(keep) == 23
  doc["joint_ids_map"] = [doc["joint_ids_map"][i] for i in keep]
  doc["default_joint_pos"] = [doc["default_joint_pos"][i] for i in keep]
  a = doc["actions"]["JointPositionAction"]
  a["scale"], a["offset"], a["joint_ids"] = [a["scale"][i] for i in keep], [a["offset"][i] for i in keep], None
  for t in ("joint_pos_rel", "joint_vel_rel", "last_action"):
    doc["observations"][t]["scale"] = [doc["observations"][t]["scale"][i] for i in keep]
  (d / "params/deploy.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
  _linear_onnx(d / "exported/policy.onnx", (9 + 3 * 23) * 5, 23, np.linspace(-1, 1, 23))
  return d, doc


def test_held_motors_stay_at_zero_with_the_yamls_gain(folder_23):
  d, doc = folder_23
  m = PolicyModel(d)
  s = m.spec
  assert s.num_joints == 29 and s.num_actions == 23 and s.groups["policy"].out_shape == (390,)
  held = [G1_JOINTS[i] for i in HELD_MOTORS]
  assert list(s.joint_names[23:]) == held
  r = PolicyRunner(m, G1_JOINTS)
  out = r.step(r.inputs(np.zeros(29), np.zeros(29), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3), None))
  a = np.linspace(-1, 1, 23)
  np.testing.assert_allclose(out.action, a, atol=1e-6)
  a_cfg = doc["actions"]["JointPositionAction"]
  want = np.zeros(29)  # held motors: 0 rad
  want[doc["joint_ids_map"]] = a * np.asarray(a_cfg["scale"]) + np.asarray(a_cfg["offset"])
  np.testing.assert_allclose(out.targets, want, atol=1e-6)
  np.testing.assert_allclose(r.stiffness[list(HELD_MOTORS)], np.asarray(doc["stiffness"])[list(HELD_MOTORS)])
  np.testing.assert_allclose(r.damping[list(HELD_MOTORS)], np.asarray(doc["damping"])[list(HELD_MOTORS)])
  # the joint observations are the policy's 23 joints: frame 0 of joint_pos_rel is q[ids] - default
  q = np.random.default_rng(1).normal(0, 0.2, 29)
  r.reset()
  obs = r.step(r.inputs(q, np.zeros(29), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3), None)).observations
  jp = obs["policy"][45:45 + 5 * 23].reshape(5, 23)[-1]  # after 3 terms x 3 values x 5 frames
  np.testing.assert_allclose(jp, q[doc["joint_ids_map"]] - np.asarray(doc["default_joint_pos"]), atol=1e-6)


def test_per_policy_joint_gains_hold_the_others_with_the_task_gain(folder_23):
  d, doc = folder_23
  doc["stiffness"] = [doc["stiffness"][m] for m in doc["joint_ids_map"]]
  doc["damping"] = [doc["damping"][m] for m in doc["joint_ids_map"]]
  doc["actions"]["JointPositionAction"]["joint_ids"] = None
  (d / "params/deploy.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
  from omnistair.deploy.unitree_rl_lab import load_robot_description

  task = load_robot_description()
  r = PolicyRunner(PolicyModel(d), G1_JOINTS)
  np.testing.assert_allclose(r.stiffness[list(HELD_MOTORS)], np.asarray(task["stiffness"])[list(HELD_MOTORS)])
  np.testing.assert_allclose(r.stiffness[doc["joint_ids_map"]], doc["stiffness"])


@pytest.mark.slow
def test_partial_policy_runs_in_the_closed_loop(folder_23):
  from omnistair.sim.closed_loop import ClosedLoopCfg, ClosedLoopSim
  from omnistair.terrain.spec import TerrainSpec

  d, _ = folder_23
  sim = ClosedLoopSim(PolicyModel(d), TerrainSpec(name="flat"), ClosedLoopCfg(seconds=1.0, maps="gt"))
  res = sim.summary(sim.run())
  assert res["policy_ticks"] > 0 and res["controller"]["errors"] == 0

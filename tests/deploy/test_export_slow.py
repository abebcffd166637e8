"""`loco export` writes every deploy.* key, from what the env built, and the runtime takes the file as is."""

import json

import numpy as np
import onnxruntime as ort
import pytest

from omnistair.deploy.metadata import KEYS
from omnistair.deploy.policy import PolicyRunner

pytestmark = pytest.mark.slow


def test_exported_policy_configures_the_runtime(exported_policy):
  from mjlab.asset_zoo.robots.unitree_g1.g1_constants import G1_ACTION_SCALE, KNEES_BENT_KEYFRAME
  from mjlab.utils.lab_api.string import resolve_matching_names_values

  _, path = exported_policy
  meta = ort.InferenceSession(path).get_modelmeta().custom_metadata_map
  assert set(KEYS) <= set(meta)
  r = PolicyRunner(path)
  s = r.spec
  assert s.task == "Omnistair-Stairs-Unitree-G1" and s.num_joints == 29 and s.joint_names[0] == "left_hip_pitch_joint"
  # the action scale at full precision (mjlab's own CSV entry rounds it to 3 decimals)
  _, names, scale = resolve_matching_names_values(G1_ACTION_SCALE, list(s.joint_names))
  np.testing.assert_allclose(s.action_scale, [scale[names.index(n)] for n in s.joint_names], rtol=1e-6)
  assert s.action_scale[0] != round(s.action_scale[0], 3)
  _, names, pose = resolve_matching_names_values(KNEES_BENT_KEYFRAME.joint_pos, list(s.joint_names))
  want = [pose[names.index(n)] if n in names else 0.0 for n in s.joint_names]
  np.testing.assert_allclose(s.default_joint_pos, want, atol=1e-7)
  np.testing.assert_allclose(s.action_scale * s.stiffness, 0.25 * s.effort_limit, rtol=1e-6)  # 0.25 e / kp
  assert s.control_dt == pytest.approx(0.02) and s.physics["timestep"] == 0.005 and s.physics["decimation"] == 4
  assert s.physics["option"]["integrator"] == "implicitfast" and s.physics["option"]["iterations"] == 10
  assert [t.name for t in s.groups["actor"].terms] == ["base_ang_vel", "projected_gravity", "command", "joint_pos",
                                                        "joint_vel", "actions"]
  assert s.groups["actor"].out_shape == (96,) and s.groups["actor_map"].out_shape == (5, 28, 20)
  assert s.inputs == (("obs", ("actor",)), ("actor_map", ("actor_map",)))
  assert s.groups["actor_map"].terms[0].params == {"clip": [-1.0, 1.0]} and s.map_history == 5
  assert s.command["ranges"]["lin_vel_y"] == [-0.6, 0.6]
  geoms = s.physics["robot_geoms"]
  assert geoms["left_foot1_collision"]["condim"] == 3 and geoms["pelvis_collision"]["condim"] == 1
  assert set(s.kinematics["sites"]) == {"left_foot", "right_foot"}
  # the runner steps it
  x = r.inputs(r.default_pose, np.zeros(29), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3), np.zeros((28, 20)))
  out = r.step(x)
  assert out.targets.shape == (29,) and np.isfinite(out.targets).all()
  # mjlab's base metadata stays beside ours
  assert json.loads(meta["map_history"]) == 5 and len(meta["joint_names"].split(",")) == 29


def test_deploy_commands_run_the_exported_policy(exported_policy):
  """deploy sim, deploy eval and bench deploy on a policy from a one-iteration CPU run (it falls; the
  harness runs)."""
  import subprocess
  import sys

  _, path = exported_policy

  def cli(*args):
    r = subprocess.run([sys.executable, "-m", "omnistair.cli.main", *args, "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)

  sim = cli("deploy", "sim", "--policy", path, "--seconds", "2")
  assert sim["task"] == "Omnistair-Stairs-Unitree-G1" and sim["policy_ticks"] > 0
  assert [t["to"] for t in sim["transitions"]][:4] == ["damping", "ramp", "hold", "policy"]
  ev = cli("deploy", "eval", "--policy", path, "--maps", "egau", "--heights", "0.15", "--duration-s", "1",
           "--settle-s", "0.2")
  assert ev["summary"]["egau"]["cases"] == 6
  b = cli("bench", "deploy", "--policy", path, "--minutes", "0.02")
  assert b["models"]["int8"]["policy_ticks"] > 0 and b["machine"]["vector_isa"]

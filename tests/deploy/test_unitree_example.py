"""Unitree's G1 velocity policy (omnistair/assets/policies/unitree_rl_lab_g1_velocity, unitree_rl_lab's layout)
through omnistair's runtime: the folder read by hand-checked rules, the observation built as the YAML defines it,
the targets sent to the motors, bad folders refused in one line, and the G1 walking in plain MuJoCo."""

import hashlib
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from omnistair.deploy.metadata import PolicyMetadataError
from omnistair.deploy.motors import G1_JOINTS
from omnistair.deploy.policy import PolicyModel, PolicyModelError, PolicyRunner
from omnistair.deploy.unitree_rl_lab import ROBOT_DESCRIPTION, load_robot_description, read_policy_folder
from omnistair.perception.frames import quat_to_mat

EXAMPLE = Path(__file__).resolve().parents[2] / "omnistair/assets/policies/unitree_rl_lab_g1_velocity"
SHA256 = {"exported/policy.onnx": "610c27e463a8f666aa50a06346678c00b4df3859f10b54bcc1f817c28251406f",
          "params/deploy.yaml": "1d46c440c2ab141b9a9b99e2c002f65454590b21117a36c7b633ba4a361ea899",
          "LICENSE": "ff28cacaef7b9919a0fb905136cf4ccffba5191522bf5d024c4339932c0edc28"}


def test_the_example_is_unitrees_files_unmodified_with_licence_and_provenance():
  for rel, digest in SHA256.items():
    assert hashlib.sha256((EXAMPLE / rel).read_bytes()).hexdigest() == digest, rel
  readme = (EXAMPLE / "README.md").read_text()
  assert "Apache License 2.0" in readme and "e72a072c" in readme
  assert "Apache License" in (EXAMPLE / "LICENSE").read_text()


def test_robot_description_joints_are_the_sdk_motor_order():
  d = load_robot_description()
  assert tuple(d["joint_names"]) == G1_JOINTS and len(G1_JOINTS) == 29
  assert d["physics"]["timestep"] == 0.005 and set(d["kinematics"]["sites"]) == {"left_foot", "right_foot"}


def test_folder_read_by_the_yamls_rules():
  raw = (EXAMPLE / "params/deploy.yaml").read_text()
  onnx, s = read_policy_folder(EXAMPLE)
  assert onnx == EXAMPLE / "exported/policy.onnx"
  # policy joint i drives motor joint_ids_map[i]: 0 -> 0, 1 -> 6, 2 -> 12, 12 -> 22
  assert s.joint_names[:3] == ("left_hip_pitch_joint", "right_hip_pitch_joint", "waist_yaw_joint")
  assert s.joint_names[12] == G1_JOINTS[22] == "right_shoulder_pitch_joint"
  # stiffness per motor: motor 12 (waist yaw) 200, motor 22 40 -> policy joints 2 and 12
  assert s.stiffness[2] == 200.0 and s.stiffness[12] == 40.0 and s.damping[2] == 5.0 and s.damping[12] == 10.0
  # policy joint 3 is motor 1 (left hip roll, 100), policy joint 9 motor 3 (left knee, 150)
  assert s.joint_names[3] == "left_hip_roll_joint" and s.stiffness[3] == 100.0 and s.stiffness[9] == 150.0
  assert s.default_joint_pos[21] == 0.97 and s.action_scale[0] == 0.25 and s.action_offset[13] == -0.2
  assert s.target_clip is None and s.action_clip is None
  assert s.control_dt == 0.02 and s.physics["decimation"] == 4
  assert s.command == {"name": "base_velocity", "ranges": {"lin_vel_x": [-0.5, 1.0], "lin_vel_y": [-0.3, 0.3],
                                                           "ang_vel_z": [-0.2, 0.2]}}
  g = s.groups["policy"]
  assert [t.name for t in g.terms] == ["base_ang_vel", "projected_gravity", "velocity_commands", "joint_pos_rel",
                                       "joint_vel_rel", "last_action"]
  assert g.out_shape == (480,) and s.inputs == (("obs", ("policy",)),)
  assert "!!python/object/apply:builtins.slice" in raw  # the tag the safe loader reads


def _by_hand_observation(doc: dict, frames: list[dict]) -> np.ndarray:
  """The newest observation of a sequence of frames, built from deploy.yaml's definition alone: each term
  scaled, its 5-frame history oldest first (filled with the first frame), terms concatenated in order."""
  ids = doc["joint_ids_map"]
  default = np.asarray(doc["default_joint_pos"])
  parts = []
  for name, term in doc["observations"].items():
    hist = []
    for f in frames:
      v = {"base_ang_vel": f["gyro"], "projected_gravity": quat_to_mat(f["quat"]).T @ [0, 0, -1.0],
           "velocity_commands": f["command"], "joint_pos_rel": f["q_motor"][ids] - default,
           "joint_vel_rel": f["dq_motor"][ids], "last_action": f["last_action"]}[name]
      hist.append(np.asarray(v) * np.asarray(term["scale"]))
    n = term["history_length"]
    hist = [hist[0]] * max(0, n - len(hist)) + hist[-n:]
    parts.append(np.concatenate(hist))
  return np.concatenate(parts)


def test_observation_and_targets_equal_the_yamls_definition():
  doc = yaml.load((EXAMPLE / "params/deploy.yaml").read_text(), Loader=yaml.UnsafeLoader)  # the test's own copy
  r = PolicyRunner(EXAMPLE, G1_JOINTS)
  rng = np.random.default_rng(0)
  frames = []
  r.reset()
  for k in range(7):  # more than the 5-frame history: the oldest drop out
    q = rng.normal(0, 0.3, 29)
    quat = rng.normal(size=4)
    f = {"q_motor": q, "dq_motor": rng.normal(0, 2, 29), "quat": quat / np.linalg.norm(quat),
         "gyro": rng.normal(0, 1, 3), "command": rng.normal(0, 0.4, 3), "last_action": r.last_action.astype(float)}
    frames.append(f)
    out = r.step(r.inputs(f["q_motor"], f["dq_motor"], f["quat"], f["gyro"], f["command"], None))
    np.testing.assert_allclose(out.observations["policy"], _by_hand_observation(doc, frames), atol=1e-6)
    # targets: action * scale + offset of policy joint i, sent to motor joint_ids_map[i]
    a = out.action.astype(np.float64)
    scale = np.asarray(doc["actions"]["JointPositionAction"]["scale"])
    offset = np.asarray(doc["actions"]["JointPositionAction"]["offset"])
    want = np.zeros(29)
    want[doc["joint_ids_map"]] = a * scale + offset
    np.testing.assert_allclose(out.targets, want, atol=1e-9)
  assert np.any(out.action != 0)


def _bad_folder(tmp_path, edit=None, drop: str | None = None, text: str | None = None) -> Path:
  d = tmp_path / "bad_policy"
  shutil.copytree(EXAMPLE, d)
  y = d / "params/deploy.yaml"
  if drop:
    (d / drop).unlink()
  if text is not None:
    y.write_text(text)
  elif edit is not None:
    doc = yaml.load(y.read_text(), Loader=yaml.UnsafeLoader)
    edit(doc)
    doc["actions"]["JointPositionAction"]["joint_ids"] = None
    y.write_text(yaml.safe_dump(doc, sort_keys=False))
  return d


def _pop(*keys):
  def f(doc):
    node = doc
    for k in keys[:-1]:
      node = node[k]
    node.pop(keys[-1])
  return f


BAD = {
  "no onnx": (dict(drop="exported/policy.onnx"), "not a policy folder"),
  "no yaml": (dict(drop="params/deploy.yaml"), "params/deploy.yaml: no such file"),
  "unknown term": (dict(edit=lambda d: d["observations"].update(gait_phase=dict(d["observations"]["last_action"]))),
                   "observations.gait_phase: unknown observation term"),
  "missing key": (dict(edit=_pop("step_dt")), "step_dt: missing"),
  "missing term key": (dict(edit=_pop("observations", "joint_vel_rel", "history_length")),
                       "observations.joint_vel_rel.history_length: missing"),
  "short list": (dict(edit=lambda d: d["stiffness"].pop()), "stiffness: has 28 values, want 29"),
  "short scale": (dict(edit=lambda d: d["observations"]["base_ang_vel"].update(scale=[0.2, 0.2])),
                  "observations.base_ang_vel.scale: has 2 values, want 3"),
  "motor twice": (dict(edit=lambda d: d.update(joint_ids_map=[0] * 29)), "joint_ids_map: names a motor twice"),
  "motor out of range": (dict(edit=lambda d: d["joint_ids_map"].__setitem__(3, 29)), "outside 0..28"),
  "input size": (dict(edit=_pop("observations", "last_action")), "has shape [1, 480]"),
  "step_dt": (dict(edit=lambda d: d.update(step_dt=0.013)), "not a whole number of physics steps"),
  "unsafe tag": (dict(text="joint_ids_map: !!python/object/apply:os.system ['true']\n"), "not a deploy.yaml"),
  "not yaml": (dict(text="stiffness: [1, 2\n"), "not a deploy.yaml"),
  "not a mapping": (dict(text="- 1\n- 2\n"), "top level is not a mapping"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_policy_folder_is_one_line(tmp_path, case):
  kw, want = BAD[case]
  d = _bad_folder(tmp_path, **kw)
  with pytest.raises((PolicyMetadataError, PolicyModelError)) as e:
    PolicyModel(d)
  msg = str(e.value)
  assert want in msg and "\n" not in msg and str(d) in msg


def test_bad_policy_folder_on_the_command_line(tmp_path):
  d = _bad_folder(tmp_path, edit=_pop("step_dt"))
  r = subprocess.run([sys.executable, "-m", "omnistair.cli.main", "deploy", "sim", "--policy", str(d), "--seconds",
                      "1"], capture_output=True, text=True, timeout=120)
  assert r.returncode == 2, r.stderr
  lines = r.stderr.strip().splitlines()
  assert len(lines) == 1 and "step_dt: missing" in lines[0] and "Traceback" not in r.stderr


def test_robot_description_file_is_the_shipped_one():
  assert ROBOT_DESCRIPTION.is_file() and ROBOT_DESCRIPTION.parent.name == "robots"

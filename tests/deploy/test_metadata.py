"""A policy file missing any deployment key, or holding a malformed one, is refused with one line naming it."""

import json

import numpy as np
import pytest

from g1_policy import g1_values, write_policy
from omnistair.deploy.metadata import KEYS, PolicyMetadataError, parse
from omnistair.deploy.policy import PolicyModelError, PolicyRunner
from omnistair.errors import InputFileError


def test_round_trip_keeps_full_precision(policy_file):
  r = PolicyRunner(policy_file)
  v = g1_values()
  assert r.spec.joint_names == tuple(v["deploy.joint_names"])
  np.testing.assert_array_equal(r.spec.action_scale, v["deploy.action_scale"])  # not mjlab's 3 decimals
  assert r.spec.action_scale[0] == 0.25 * 88.0 / 40.0
  assert r.spec.map_history == 5 and r.spec.control_dt == 0.02
  assert r.spec.groups["actor"].out_shape == (96,) and r.spec.groups["actor_map"].out_shape == (5, 28, 20)


@pytest.mark.parametrize("key", sorted(KEYS))
def test_missing_key_is_one_line_naming_it(tmp_path, key):
  path = write_policy(tmp_path / "p.onnx", drop=(key,))
  with pytest.raises(PolicyMetadataError) as e:
    PolicyRunner(path)
  msg = str(e.value)
  assert key in msg and str(path) in msg and "\n" not in msg
  assert isinstance(e.value, InputFileError)


@pytest.mark.parametrize("key,value,words", [
  ("deploy.format", '"something-else/1"', "want"),
  ("deploy.action_scale", "[1.0, 2.0]", "one per joint"),
  ("deploy.default_joint_pos", "not json", "not JSON"),
  ("deploy.joint_stiffness", json.dumps([float("nan")] * 29).replace("NaN", "1e999"), "non-finite"),
  ("deploy.map_grid", json.dumps({"nx": 30, "ny": 20, "resolution": 0.05, "x_min": -0.7, "y_min": -0.5}),
   "differs from omnistair.grid.GRID"),
  ("deploy.map_history", "0", ">= 1"),
  ("deploy.control_dt", "-0.02", "positive"),
  ("deploy.action_clip", "-1", "positive"),
  ("deploy.policy_inputs", json.dumps([{"name": "obs", "groups": ["proprio"]}]), "unknown groups"),
])
def test_malformed_value_is_named(tmp_path, key, value, words):
  path = write_policy(tmp_path / "p.onnx", raw={key: value})
  with pytest.raises(PolicyMetadataError, match=words) as e:
    PolicyRunner(path)
  assert key in str(e.value)


def test_term_without_onboard_reading_is_refused(tmp_path):
  v = g1_values()
  v["deploy.observations"]["actor"][0]["params"]["sensor_name"] = "robot/imu_lin_vel"  # critic-only
  with pytest.raises(PolicyMetadataError, match="imu_lin_vel.*not on the robot"):
    PolicyRunner(write_policy(tmp_path / "p.onnx", v))
  v = g1_values()
  v["deploy.observations"]["actor"][1]["func"] = "base_lin_vel"
  with pytest.raises(PolicyMetadataError, match="actor/projected_gravity.*no onboard reading"):
    PolicyRunner(write_policy(tmp_path / "q.onnx", v))


def test_onnx_inputs_must_match_the_groups(tmp_path):
  v = g1_values()
  v["deploy.observations"]["actor"] = v["deploy.observations"]["actor"][:-1]  # 67 values, the graph takes 96
  with pytest.raises(PolicyModelError, match="'obs' has shape \\[1, 96\\].*give \\[1, 67\\]"):
    PolicyRunner(write_policy(tmp_path / "p.onnx", v, obs_dim=96))


def test_missing_and_corrupt_files(tmp_path):
  with pytest.raises(PolicyModelError, match="no such policy file"):
    PolicyRunner(tmp_path / "none.onnx")
  bad = tmp_path / "bad.onnx"
  bad.write_bytes(b"not a model")
  with pytest.raises(PolicyModelError, match="corrupt or unreadable"):
    PolicyRunner(bad)
  with pytest.raises(PolicyMetadataError, match="not a policy folder"):  # a folder is read as unitree_rl_lab's
    PolicyRunner(tmp_path)


def test_parse_names_the_source():
  with pytest.raises(PolicyMetadataError, match="^robot.onnx: no policy metadata key 'deploy.format'"):
    parse({}, "robot.onnx")


def test_an_mjlab_export_is_told_what_it_lacks():
  """mjlab's own exporter writes joint names, gains, default pose, observation names/scales/history and the
  action scale as CSV: not enough to run on the robot, and the message says what is missing."""
  meta = {"joint_names": "a,b", "joint_stiffness": "40.0,40.0", "default_joint_pos": "0.0,0.0",
          "observation_names": "base_lin_vel,base_ang_vel", "action_scale": "0.548,0.351", "run_path": "x"}
  with pytest.raises(PolicyMetadataError, match="^run.onnx: an ONNX of mjlab's own exporter.*omnistair loco export"):
    parse(meta, "run.onnx")

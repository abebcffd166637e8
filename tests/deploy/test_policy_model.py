"""The policy file opened once and shared by runners of any joint order; the onnxruntime session set up one way."""

import numpy as np
import pytest

from g1_policy import g1_values, write_policy
from omnistair.deploy.policy import PolicyModel, PolicyModelError, PolicyRunner, open_policy
from omnistair.perception.onnx_session import onnx_session


def test_runners_share_one_opened_model(policy_file):
  model = PolicyModel(policy_file)
  assert open_policy(model) is model
  names = model.spec.joint_names
  a = PolicyRunner(model)
  b = PolicyRunner(model, robot_joint_names=tuple(reversed(names)))
  assert a.session is b.session is model.session and a.spec is b.spec and a.path == model.path
  np.testing.assert_array_equal(b.default_pose, a.default_pose[::-1])


def test_clip_is_applied_once_and_the_targets_follow_it(tmp_path):
  v = g1_values()
  v["deploy.action_clip"] = 0.3
  r = PolicyRunner(write_policy(tmp_path / "p.onnx", v))
  a = r.clip(np.array([1.0, -1.0, 0.1] + [0.0] * 26))
  assert a.dtype == np.float32 and a[:3].tolist() == [np.float32(0.3), np.float32(-0.3), np.float32(0.1)]
  # target = default + scale * clip(action): joint 0 at 0.3, whatever the raw action beyond the clip
  want = r.spec.default_joint_pos[0] + r.spec.action_scale[0] * np.float64(np.float32(0.3))
  assert r.targets(np.full(29, 5.0))[0] == want  # robot order = policy order here


def test_session_errors_name_the_file_in_the_callers_class(tmp_path):
  bad = tmp_path / "bad.onnx"
  bad.write_bytes(b"not a model")
  with pytest.raises(PolicyModelError, match=r"bad.onnx: corrupt or unreadable ONNX file"):
    onnx_session(bad, 1, ["CPUExecutionProvider"], PolicyModelError)
  s = onnx_session(write_policy(tmp_path / "p.onnx"), 2, ["CPUExecutionProvider"], PolicyModelError)
  assert s.get_providers() == ["CPUExecutionProvider"] and s.get_session_options().intra_op_num_threads == 2

"""Fixtures of the deploy tests (helpers in g1_policy.py)."""

import pytest

from g1_policy import write_policy


@pytest.fixture
def policy_file(tmp_path):
  """The synthetic G1 policy of g1_policy.py (zero weights)."""
  return write_policy(tmp_path / "policy.onnx")


TASK = "Omnistair-Stairs-Unitree-G1"


@pytest.fixture(scope="session")
def exported_policy(tmp_path_factory):
  """(checkpoint, policy ONNX) of a one-iteration CPU training run of the stair task, exported by
  `loco export`'s function (slow: builds mjlab envs)."""
  from omnistair.tasks.tools import export, train

  out = tmp_path_factory.mktemp("policy")
  s = train(TASK, num_envs=2, max_iterations=1, minutes=None, log_dir=str(out / "run"), device="cpu",
            num_steps_per_env=2)
  e = export(s["checkpoint"], TASK, str(out / "policy.onnx"))
  return s["checkpoint"], e["onnx"]

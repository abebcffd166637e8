"""Fixtures of the deploy tests (helpers in g1_policy.py)."""

import pytest

from g1_policy import write_policy


@pytest.fixture
def policy_file(tmp_path):
  """The synthetic G1 policy of g1_policy.py (zero weights)."""
  return write_policy(tmp_path / "policy.onnx")

"""Fixtures of the DDS tests: a domain id of this test session, so that concurrent sessions on one machine
never share a domain (every participant binds to the loopback interface only)."""

import os

import pytest


@pytest.fixture(scope="session")
def domain_id() -> int:
  return 100 + os.getpid() % 60


@pytest.fixture(scope="session")
def other_domain_id(domain_id) -> int:
  return domain_id + 60


import sys  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "deploy"))  # the synthetic G1 policy of the deploy tests


def stiff_values() -> dict:
  """The deploy tests' synthetic G1 policy (zero weights: its action is 0, the targets the default pose) with
  gains that hold the G1 up by PD alone: legs and waist 200 N m/rad, ankles 400, kd 6; arms 40 / 1."""
  from g1_policy import g1_values

  v = g1_values()

  def gains(n):
    if "ankle" in n:
      return 400.0, 6.0
    if any(k in n for k in ("hip", "knee", "waist")):
      return 200.0, 6.0
    return 40.0, 1.0

  names = v["deploy.joint_names"]
  v["deploy.joint_stiffness"] = [gains(n)[0] for n in names]
  v["deploy.joint_damping"] = [gains(n)[1] for n in names]
  v["deploy.action_scale"] = [0.25 * e / k for e, k in zip(v["deploy.joint_effort_limit"], v["deploy.joint_stiffness"])]
  return v


@pytest.fixture(scope="module")
def stiff_policy(tmp_path_factory) -> str:
  from g1_policy import write_policy

  return write_policy(tmp_path_factory.mktemp("policy") / "stiff.onnx", stiff_values())


@pytest.fixture(scope="module")
def flat_terrain(tmp_path_factory) -> str:
  p = tmp_path_factory.mktemp("terrain") / "flat.yaml"
  p.write_text("name: flat\nfeatures: []\n")
  return str(p)

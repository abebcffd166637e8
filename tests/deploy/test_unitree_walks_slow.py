"""Unitree's G1 velocity policy walks in omnistair's sim2sim (plain MuJoCo, the task's G1 with the YAML's gains,
the onboard controller in the loop): 20 s on flat ground per command, no fall. The policy is blind, so the map
source (ground truth here) makes no difference to it."""

from pathlib import Path

import numpy as np
import pytest

from omnistair.deploy.commands import CommandSegment
from omnistair.deploy.policy import PolicyModel
from omnistair.sim.closed_loop import ClosedLoopCfg, ClosedLoopSim
from omnistair.terrain.spec import TerrainSpec

pytestmark = pytest.mark.slow

EXAMPLE = Path(__file__).resolve().parents[2] / "omnistair/assets/policies/unitree_rl_lab_g1_velocity"


@pytest.fixture(scope="module")
def model():
  return PolicyModel(EXAMPLE)


def _walk(model, vx=0.0, vy=0.0, wz=0.0, seconds=20.0):
  cfg = ClosedLoopCfg(seconds=seconds, maps="gt", command=(CommandSegment(1e9, vx, vy, wz),))
  sim = ClosedLoopSim(model, TerrainSpec(name="flat"), cfg)
  run = sim.run()
  return sim.summary(run), np.asarray(run.base_pose)


@pytest.mark.parametrize("vx, vy, wz", [(0.5, 0.0, 0.0), (-0.5, 0.0, 0.0), (0.0, 0.3, 0.0), (0.0, 0.0, 0.5)])
def test_walks_without_falling(model, vx, vy, wz):
  res, pose = _walk(model, vx, vy, wz)
  assert res["falls"] == 0 and res["simulated_s"] == pytest.approx(20.0), res["fall_cause"]
  moved = pose[-1, :2] - pose[0, :2]
  if vx > 0:
    assert moved[0] >= 8.0  # 0.5 m/s for 19.4 s after the walk request: 9.7 m if tracked exactly
  elif vx < 0:
    assert moved[0] <= -6.0
  elif vy > 0:
    assert moved[1] >= 4.0
  else:  # 0.5 rad/s is clamped to the trained 0.2, which this policy barely tracks: it turns on the spot
    assert np.linalg.norm(moved) < 1.0


def test_zero_command_stands_in_place(model):
  res, pose = _walk(model)
  assert res["falls"] == 0
  assert np.linalg.norm(pose[-1, :2] - pose[0, :2]) < 0.3

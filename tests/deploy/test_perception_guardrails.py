"""The onboard perception with EGAU in its guardrails: an empty map falls back to the raw map, counted."""

import numpy as np

from omnistair.deploy.messages import Cloud
from omnistair.deploy.odometry import OdometryBuffer
from omnistair.deploy.perception import OnboardPerception
from omnistair.perception.frames import FootFrame
from omnistair.perception.recon_onnx import SHIPPED_MODEL, ReconRunner

UP = np.array([1.0, 0.0, 0.0, 0.0])
BASE = np.array([0.0, 0.0, 0.78])


def test_nothing_fused_falls_back_to_the_raw_map_then_a_cloud_is_reconstructed():
  odo = OdometryBuffer()
  for k in range(11):
    odo.add(0.01 * k, BASE, UP)
  p = OnboardPerception(odo, ReconRunner(SHIPPED_MODEL, num_threads=1))
  assert p.mode == "egau" and p.stats["recon_fallbacks"] == 0  # the warm-up run is not a tick
  frame = FootFrame(0.0, 0.0, 0.0, 0.0)
  pm = p.policy_map(0.0, frame, BASE)
  assert pm.guardrails["fallback"] and pm.guardrails["measured"] == 0
  assert (pm.height == 0).all() and pm.height.dtype == np.float32  # as in raw mode: 0 in unmeasured cells
  assert p.stats["recon_fallbacks"] == 1
  # a flat floor 1 m below a sensor on the base: seen, the network runs, no fallback
  rng = np.random.default_rng(0)
  xy = rng.uniform(-1.0, 1.0, (40000, 2))
  world = np.column_stack([xy, np.zeros(len(xy))])
  sensor_b = np.array([0.0, 0.0, 1.0])
  assert p.add_cloud(Cloud(0.05, world - BASE - sensor_b, sensor_b, np.eye(3))) == "fused"
  pm = p.policy_map(0.05, frame, BASE)
  assert not pm.guardrails["fallback"] and pm.guardrails["outliers"] == 0
  assert np.abs(pm.height).max() < 0.05 and p.stats["recon_fallbacks"] == 1

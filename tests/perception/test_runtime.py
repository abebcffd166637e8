"""Background fusion: submit never blocks, the latest frame wins, extraction runs meanwhile."""

import time

import numpy as np

from omnistair.perception.frames import FootFrame
from omnistair.perception.rolling_map import RollingMap
from omnistair.perception.runtime import AsyncFusion

SENSOR = np.array([0.0, 0.0, 1.2])
BASE = np.array([0.0, 0.0, 0.78])


def plane(z, n=20000, seed=0):
  rng = np.random.default_rng(seed)
  xy = rng.uniform(-1.2, 1.2, (n, 2))
  return np.column_stack([xy, np.full(n, z)])


def test_async_fusion_fuses_latest_and_extracts_meanwhile():
  m = RollingMap()
  with AsyncFusion(m) as fusion:
    t0 = time.perf_counter()
    for k in range(30):
      fusion.submit(plane(0.01 * k, seed=k), SENSOR, BASE, 0.1 * (k + 1))
      m.extract(FootFrame(0.0, 0.0, 0.0, 0.0), 0.1 * (k + 1))
    submit_and_extract = time.perf_counter() - t0
    assert fusion.wait_idle()
  st = fusion.stats
  assert st["submitted"] == 30 and st["fused"] + st["replaced"] == 30 and st["errors"] == 0
  assert m.stats["fused_frames"] == st["fused"]
  assert m.snapshot.t == 3.0  # the last frame is never the one dropped
  assert submit_and_extract < 5.0


def test_bad_input_in_the_background_is_counted_not_fatal():
  m = RollingMap()
  with AsyncFusion(m) as fusion:
    fusion.submit("not a cloud", SENSOR, BASE, 0.1)
    assert fusion.wait_idle()
    fusion.submit(plane(0.0), SENSOR, BASE, 0.2)
    assert fusion.wait_idle()
  assert m.stats["bad_frames"] == 1 and m.stats["fused_frames"] == 1
  assert m.extract(FootFrame(0.0, 0.0, 0.0, 0.0), 0.2).coverage == 1.0


def test_a_million_point_cloud_does_not_stall_extraction():
  m = RollingMap()
  with AsyncFusion(m) as fusion:
    fusion.submit(plane(0.0), SENSOR, BASE, 0.1)
    assert fusion.wait_idle()
    huge = plane(0.05, n=1_000_000, seed=1)
    fusion.submit(huge, SENSOR, BASE, 0.2)
    worst = 0.0
    t_end = time.perf_counter() + 0.5
    while time.perf_counter() < t_end:
      t0 = time.perf_counter()
      lm = m.extract(FootFrame(0.0, 0.0, 0.0, 0.0), 0.2)
      worst = max(worst, time.perf_counter() - t0)
      assert lm.coverage == 1.0
    assert fusion.wait_idle(timeout=30.0)
  assert worst < 0.1, f"an extraction took {worst * 1e3:.1f} ms while a 1e6-point cloud was fused"
  assert m.stats["decimated_points"] == 800_000

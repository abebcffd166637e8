"""Replay's nominal base height places the terrain band's soles: the same ceiling is overhead (dropped, counted) or
terrain depending on it."""

import numpy as np

from omnistair.io.ros2 import BagEvent
from omnistair.perception.rolling_map import RollingMapCfg
from omnistair.replay import ReplayCfg, replay


def _stats(nominal_base_height):
  ceiling = np.column_stack([np.full(100, 1.0), np.linspace(-0.1, 0.1, 100), np.full(100, 2.0)]).astype(np.float32)
  ev = [BagEvent("odom", 0.02 * k, pos=np.array([0.0, 0.0, 0.78]), quat=np.array([1.0, 0, 0, 0]),
                 frame_id="odom") for k in range(10)]
  ev.insert(5, BagEvent("cloud", 0.08, points=ceiling, frame_id="odom"))
  cfg = ReplayCfg(cloud_frame="odom", nominal_base_height=nominal_base_height,
                  map=RollingMapCfg(max_rise=1.8, max_rise_slope=0.0))
  run = replay(ev, cfg, extrinsic=(np.zeros(3), np.eye(3)))
  list(run)
  return run.stats


def test_the_band_stands_on_the_soles_the_nominal_base_height_gives():
  st = _stats(0.78)  # soles at 0: the ceiling is 2.0 m up, over the 1.8 m band
  assert st.fused == 1 and st.map["dropped_overhead"] == 100 and st.map["points_fused"] == 0
  st = _stats(0.5)  # soles at 0.28: it is 1.72 m up, inside the band
  assert st.fused == 1 and st.map["dropped_overhead"] == 0 and st.map["points_fused"] == 100

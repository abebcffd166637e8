"""A simulated run written to a bag and replayed gives the maps the live pipeline gave."""

import numpy as np

from omnistair.io.extrinsic import g1_mid360
from omnistair.io.ros2 import BagWriter, pose_to_odometry, read_bag, xyz_to_pointcloud2
from omnistair.replay import ReplayCfg, replay
from omnistair.sim.courses import demo_course, demo_route
from omnistair.sim.motion import Route
from omnistair.sim.pipeline import MappingSim, PipelineCfg


def test_replayed_bag_matches_the_live_pipeline(tmp_path):
  full = demo_route()
  route = Route(full.start_xy, full.start_yaw, full.segments[:1])  # 4 s of forward ascent
  sim = MappingSim(demo_course(), PipelineCfg(with_baseline=False), seed=1)
  live = {}
  with BagWriter(tmp_path / "bag", {"/cloud": "sensor_msgs/msg/PointCloud2", "/odom": "nav_msgs/msg/Odometry"}) as bag:
    for step in sim.run(route):
      if step.fused:
        bag.write("/cloud", xyz_to_pointcloud2(step.points_sensor, step.t, "mid360"), step.t)
      bag.write("/odom", pose_to_odometry(step.t, step.est_pos, step.est_quat), step.t)
      live[round(step.t, 6)] = (step.local.height + step.frame_est.z, step.local.invalid)
  stats = {}
  seen = []

  def reconstruct(lm):  # gets the whole local map: its info carries the cell inputs a network may take
    seen.append(lm)
    return np.where(lm.invalid, 0.0, lm.height) + 1.0

  frames = list(replay(read_bag(tmp_path / "bag", "/cloud", "/odom", stats), ReplayCfg(),
                       extrinsic=g1_mid360().as_tuple(), reconstruct=reconstruct))
  assert stats["bad_messages"] == 0
  assert len(seen) == len(frames) and all(np.array_equal(f.recon, f.height + 1.0) for f in frames)
  assert all(lm.info["cell_offset"].shape == (28, 20, 2) for lm in seen if lm.info.get("status") == "ok")
  assert any(lm.info.get("status") == "ok" for lm in seen)
  assert len(frames) == len(live)
  compared = 0
  for f in frames:
    h, inv = live[round(f.t, 6)]
    assert np.array_equal(f.invalid, inv)
    np.testing.assert_allclose((f.height + f.frame.z)[~inv], h[~inv], atol=1e-4)
    compared += int((~inv).sum())
  assert compared > 10_000

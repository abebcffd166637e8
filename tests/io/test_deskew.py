"""Clouds with per-point times (Livox CustomMsg offset_time) taken while the robot walks: deskewing places each
point with the pose at its own time, so a step edge reads where it is."""

import numpy as np
from synthetic_bags import extrinsic

from omnistair.io.ros2 import BagEvent
from omnistair.replay import ReplayCfg, deskew, poses_at, replay

EDGE_X, RISE, SPEED = 1.5, 0.15, 1.0  # a 0.15 m step at x = 1.5 m, the robot walking +x at 1 m/s


def _events(rng):
  p_bs, r_bs = extrinsic()
  out = []
  for k in range(201):  # 100 Hz odometry over 2 s
    t = 0.01 * k
    out.append((t, 1, BagEvent("odom", t, pos=np.array([SPEED * t, 0.0, 0.78]), quat=np.array([1.0, 0, 0, 0]))))
  for t in np.arange(0.3, 1.65, 0.1):
    xy = np.column_stack([SPEED * t + rng.uniform(-1.2, 1.3, 6000), rng.uniform(-0.6, 0.6, 6000)])
    world = np.column_stack([xy, np.where(xy[:, 0] >= EDGE_X, RISE, 0.0)])
    dt = rng.uniform(0.0, 0.1, 6000)  # each point measured within the 100 ms frame
    sensor = np.column_stack([SPEED * (t + dt), np.zeros(6000), np.full(6000, 0.78)]) + p_bs
    pts = np.einsum("ji,nj->ni", r_bs, world - sensor).astype(np.float32)  # R^T (p_w - s(t_i))
    out.append((t + 0.1, 0, BagEvent("cloud", float(t), points=pts, point_dt=dt, frame_id="livox_frame")))
  return [e for _, _, e in sorted(out, key=lambda x: (x[0], x[1]))]  # a cloud arrives when its frame ends


def _errors(cfg):
  run = replay(_events(np.random.default_rng(0)), cfg, extrinsic=extrinsic())
  frames, stats = list(run), run.stats
  f = frames[-1]
  xs = f.frame.x + (-0.7 + 0.05 * (np.arange(28) + 0.5))  # world x of the cell centres (yaw 0)
  truth = np.where(xs >= EDGE_X, RISE, 0.0)[:, None] * np.ones((1, 20))
  keep = (np.abs(xs - EDGE_X) > 0.05)[:, None] & ~f.invalid
  return np.abs(f.height - truth)[keep], stats


def test_deskewed_points_put_the_step_edge_where_it_is():
  err, stats = _errors(ReplayCfg())
  assert stats.deskewed == stats.fused == 14 and err.size > 200
  assert err.max() < 0.01
  skewed, stats = _errors(ReplayCfg(deskew=False))
  assert stats.deskewed == 0 and skewed.max() > 0.1  # points shifted up to 10 cm back: the riser moves


def test_poses_are_interpolated_between_samples_and_held_at_the_ends():
  q90 = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
  poses = [(0.0, np.zeros(3), np.array([1.0, 0, 0, 0])), (1.0, np.array([2.0, 0, 0]), q90)]
  trajectory = tuple(np.array([p[i] for p in poses]) for i in range(3))
  pos, quat = poses_at(*trajectory, np.array([-1.0, 0.5, 2.0, 0.25]))
  np.testing.assert_allclose(pos, [[0, 0, 0], [1, 0, 0], [2, 0, 0], [0.5, 0, 0]])
  np.testing.assert_allclose(quat[1], [np.cos(np.pi / 8), 0, 0, np.sin(np.pi / 8)], atol=1e-12)  # 45 degrees
  np.testing.assert_allclose(quat[3], [np.cos(np.pi / 16), 0, 0, np.sin(np.pi / 16)], atol=1e-12)  # slerp: 22.5
  np.testing.assert_allclose(quat[[0, 2]], [[1, 0, 0, 0], q90], atol=1e-12)
  pts = deskew(np.array([[1.0, 0, 0], [1.0, 0, 0]]), np.array([0.0, 1.0]), trajectory, np.zeros(3), np.eye(3), bins=1)
  np.testing.assert_allclose(pts, [[1.0 + 0.5 ** 0.5, 0.5 ** 0.5, 0]] * 2, atol=1e-12)  # one bin: the pose at 0.5 s
  pts = deskew(np.array([[1.0, 0, 0], [1.0, 0, 0]]), np.array([0.0, 1.0]), trajectory, np.zeros(3), np.eye(3), bins=2)
  np.testing.assert_allclose(pts[0], [0.5 + np.cos(np.pi / 8), np.sin(np.pi / 8), 0], atol=1e-12)  # bin at 0.25 s


def test_points_in_time_order_and_shuffled_deskew_alike():
  rng = np.random.default_rng(2)
  q = np.array([np.cos(0.2), 0.1, 0.0, np.sin(0.2)])
  k = np.arange(20)
  q = q / np.linalg.norm(q)
  trajectory = (0.01 * k, np.column_stack([0.02 * k, -0.01 * k, np.full(20, 0.78)]), np.tile(q, (20, 1)))
  p_bs, r_bs = extrinsic()
  pts, t = rng.normal(size=(5000, 3)), np.sort(rng.uniform(0.05, 0.15, 5000))
  ordered = deskew(pts, t, trajectory, p_bs, r_bs)
  perm = rng.permutation(5000)
  np.testing.assert_allclose(deskew(pts[perm], t[perm], trajectory, p_bs, r_bs), ordered[perm], atol=1e-12)

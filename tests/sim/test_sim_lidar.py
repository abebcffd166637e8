"""Mid-360 simulation: pattern window, geometry of returns, noise, ray drop, self-occlusion, range."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from omnistair.sim.lidar import Mid360, Mid360Cfg, bench_lidar, drop_probabilities, load_pattern
from omnistair.sim.robot import KinematicG1, gait_base_height, gait_joint_pos
from omnistair.sim.scene import build_scene
from omnistair.terrain.heights import height_at
from omnistair.terrain.spec import Box, Stairs, TerrainSpec

EXACT = Mid360Cfg(noise_sigma0=0.0, noise_sigma_per_m=0.0, p_random=0.0, incidence_drop_max=0.0,
                  steep_drop_max=0.0)
STEP_H = 0.15
STEP = TerrainSpec((Box(center=(1.6, 0.0), size=(1.2, 4.0), height=STEP_H),), name="one_step")
STAIRS = TerrainSpec((
  Stairs(origin=(0.9, 0.0), yaw=0.0, width=3.0, treads=(0.3,) * 6 + (1.5,), risers=(0.15,) * 7),
  Stairs(origin=(0.0, 0.9), yaw=math.pi / 2, width=3.0, treads=(0.25,) * 6 + (1.5,), risers=(0.15,) * 7),
  Stairs(origin=(-0.9, 0.0), yaw=math.pi, width=3.0, treads=(0.2,) * 6 + (1.5,), risers=(0.15,) * 7),
), name="stairs_around")


def _stand(model, joint_pos=None) -> KinematicG1:
  robot = KinematicG1(model)
  robot.set_state(np.array([0.0, 0.0, gait_base_height()]), np.array([1.0, 0, 0, 0]),
                  joint_pos if joint_pos is not None else gait_joint_pos(0.1, 0.25, 0.08))
  return robot


@pytest.fixture(scope="module")
def flat_model():
  return build_scene(TerrainSpec())


@pytest.fixture(scope="module")
def step_model():
  return build_scene(STEP)


@pytest.fixture(scope="module")
def stairs_model():
  return build_scene(STAIRS)


def test_pattern_is_the_real_mid360():
  ang, dirs = load_pattern()
  assert ang.shape == (800000, 2)
  assert ang[:, 1].min() == pytest.approx(-0.126, abs=2e-3) and ang[:, 1].max() == pytest.approx(0.910, abs=2e-3)
  np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0)


def test_window_advances_and_wraps(flat_model):
  lidar = Mid360(flat_model, Mid360Cfg(), np.random.default_rng(0))
  first = lidar.next_window()
  np.testing.assert_array_equal(first, np.arange(24000))
  assert lidar.index == 24000
  for _ in range(32):
    lidar.next_window()
  assert lidar.index == 33 * 24000 == 792000
  wrap = lidar.next_window()  # 792000..799999 then 0..15999
  np.testing.assert_array_equal(wrap[:8000], np.arange(792000, 800000))
  np.testing.assert_array_equal(wrap[8000:], np.arange(16000))
  assert lidar.index == 16000
  # scan() uses the same window: one scan advances by one frame
  robot = _stand(flat_model)
  lidar.scan(robot.data)
  assert lidar.index == 40000


def test_scan_uses_the_wrapped_window(flat_model):
  robot = _stand(flat_model)
  cfg = dataclasses.replace(EXACT, start_index=790000)
  scan = Mid360(flat_model, cfg, np.random.default_rng(0)).scan(robot.data)
  lidar = Mid360(flat_model, cfg, np.random.default_rng(0))
  idx = lidar.next_window()
  np.testing.assert_array_equal(idx[:10000], np.arange(790000, 800000))
  pos, mat = lidar.sensor_pose(robot.data)
  gid, dist, _ = lidar.cast(robot.data, pos, lidar.dirs[idx] @ mat.T)
  ok = (gid >= 0) & (dist >= cfg.min_range) & (dist <= cfg.max_range)
  np.testing.assert_allclose(scan.points_world, pos + (lidar.dirs[idx] @ mat.T)[ok] * dist[ok, None])


def test_counts_add_up_and_deterministic(stairs_model):
  robot = _stand(stairs_model)
  a = Mid360(stairs_model, Mid360Cfg(), np.random.default_rng(7)).scan(robot.data)
  b = Mid360(stairs_model, Mid360Cfg(), np.random.default_rng(7)).scan(robot.data)
  assert a.n_rays == 24000
  assert a.n_returns + a.n_dropped_incidence + a.n_dropped_random + a.n_no_hit == a.n_rays
  assert a.n_dropped_incidence > 0 and a.n_dropped_random > 0 and a.n_no_hit > 0
  np.testing.assert_array_equal(a.points_sensor, b.points_sensor)
  assert a.points_sensor.dtype == np.float32 and a.points_world.dtype == np.float64
  assert a.points_sensor.shape == a.points_world.shape == (a.n_returns, 3)
  assert a.hit_robot.shape == (a.n_returns,)


def test_exact_points_world_is_sensor_pose_applied(stairs_model):
  robot = _stand(stairs_model)
  scan = Mid360(stairs_model, EXACT, np.random.default_rng(0)).scan(robot.data)
  assert scan.n_dropped_incidence == scan.n_dropped_random == 0
  pos, mat = robot.sensor_pose()
  np.testing.assert_allclose(scan.sensor_pos, pos)
  np.testing.assert_allclose(scan.sensor_mat, mat)
  back = scan.points_sensor.astype(np.float64) @ mat.T + pos
  np.testing.assert_allclose(back, scan.points_world, atol=1e-4)


def test_flat_plane_heights(flat_model):
  robot = _stand(flat_model)
  cfg = Mid360Cfg()
  scan = Mid360(flat_model, cfg, np.random.default_rng(1)).scan(robot.data)
  ground = ~scan.hit_robot
  assert ground.sum() > 5000
  np.testing.assert_allclose(scan.points_world[ground, 2], 0.0, atol=1e-6)
  # noisy returns: along-ray error ~ N(0, sigma(r))
  noisy = scan.points_sensor[ground].astype(np.float64) @ scan.sensor_mat.T + scan.sensor_pos
  r_true = np.linalg.norm(scan.points_world[ground] - scan.sensor_pos, axis=1)
  r_meas = np.linalg.norm(noisy - scan.sensor_pos, axis=1)
  z = (r_meas - r_true) / cfg.sigma(r_true)
  assert abs(z.mean()) < 0.1 and 0.9 < z.std() < 1.1
  assert cfg.sigma(10.0) <= 0.02 + 1e-12


def test_one_step_heights(step_model):
  robot = _stand(step_model)
  scan = Mid360(step_model, Mid360Cfg(), np.random.default_rng(2)).scan(robot.data)
  p = scan.points_world[~scan.hit_robot]
  h = height_at(STEP, p[:, 0], p[:, 1])
  on_top = np.abs(p[:, 2] - h) < 1e-6
  riser = (np.abs(p[:, 0] - 1.0) < 1e-6) & (p[:, 2] < STEP_H + 1e-9)  # the step's front face
  other_faces = (np.abs(np.abs(p[:, 1]) - 2.0) < 1e-6) | (np.abs(p[:, 0] - 2.2) < 1e-6)
  assert np.all(on_top | riser | other_faces)
  top = on_top & (h == STEP_H)
  assert top.sum() > 500 and riser.sum() > 10
  np.testing.assert_allclose(p[top, 2], STEP_H, atol=1e-6)
  # the noisy cloud agrees with the terrain within the noise
  noisy = scan.points_sensor[~scan.hit_robot].astype(np.float64) @ scan.sensor_mat.T + scan.sensor_pos
  near = np.linalg.norm(p - scan.sensor_pos, axis=1) < 4.0
  err = noisy[top & near, 2] - STEP_H
  assert np.abs(err).max() < 5 * 0.017 and abs(err.mean()) < 0.005


def test_risers_dropped_more_than_treads(stairs_model):
  robot = _stand(stairs_model)
  kept = {}
  for name, cfg in (("exact", EXACT), ("default", Mid360Cfg())):
    lidar = Mid360(stairs_model, cfg, np.random.default_rng(3))
    counts = np.zeros(2)
    for _ in range(3):
      scan = lidar.scan(robot.data)
      p = scan.points_world[~scan.hit_robot]
      near = np.linalg.norm(p[:, :2] - scan.sensor_pos[:2], axis=1) < 3.0
      tread = np.abs(p[:, 2] - height_at(STAIRS, p[:, 0], p[:, 1])) < 1e-6
      counts += [(near & tread).sum(), (near & ~tread).sum()]
    kept[name] = counts
  tread_keep, riser_keep = kept["default"] / kept["exact"]
  assert kept["exact"][1] > 300  # risers are seen when nothing is dropped
  assert riser_keep < 0.6 * tread_keep
  assert tread_keep > 0.8


def test_drop_probabilities_model():
  cfg = Mid360Cfg()
  one = np.ones(1)
  t = np.array([True])
  assert drop_probabilities(cfg, one, one, t)[0] == 0.0  # normal incidence on a tread
  assert drop_probabilities(cfg, one, 0 * one, t)[0] == pytest.approx(cfg.steep_drop_max)  # riser, head-on
  assert drop_probabilities(cfg, one, 0 * one, ~t)[0] == 0.0  # robot surfaces: no gradient drop
  graze = np.cos(np.radians(89.5)) * one
  assert drop_probabilities(cfg, graze, one, t)[0] == pytest.approx(cfg.incidence_drop_max)
  cos = np.cos(np.radians(np.linspace(0, 90, 50)))
  p = drop_probabilities(cfg, cos, np.ones(50), np.ones(50, bool))
  assert np.all(np.diff(p) >= 0)


def test_self_occlusion_blind_zone(flat_model):
  robot = _stand(flat_model)
  lidar = Mid360(flat_model, EXACT, np.random.default_rng(0))
  scan = lidar.scan(robot.data)
  assert scan.hit_robot.sum() > 100  # shoulders are in the pattern
  robot_pts = scan.points_world[scan.hit_robot]
  assert np.all(np.linalg.norm(robot_pts[:, :2] - scan.sensor_pos[:2], axis=1) < 0.5)
  ground = scan.points_world[~scan.hit_robot]
  r_h = np.linalg.norm(ground[:, :2] - scan.sensor_pos[:2], axis=1)
  assert r_h.min() > 0.6  # the blind zone under the robot


def test_legs_in_view_occlude(flat_model):
  """A leg raised forward enters the pattern: rays hit its meshes (group 2) and shadow the ground."""
  robot = _stand(flat_model, {"left_hip_pitch_joint": -1.2, "left_knee_joint": 0.3})
  lidar = Mid360(flat_model, EXACT, np.random.default_rng(0))
  pos, mat = lidar.sensor_pose(robot.data)
  leg_bodies = {flat_model.body(n).id for n in ("left_knee_link", "left_ankle_pitch_link", "left_ankle_roll_link")}
  leg_hits = 0
  for _ in range(10):
    gid, dist, _ = lidar.cast(robot.data, pos, lidar.dirs[lidar.next_window()] @ mat.T)
    bodies = flat_model.geom_bodyid[gid[gid >= 0]]
    leg_hits += int(np.isin(bodies, list(leg_bodies)).sum())
    assert np.all(flat_model.geom_group[gid[gid >= 0]] != 3)  # collision capsules are not hit
  assert leg_hits > 50
  # the same rays without the robot reach the ground
  no_robot = Mid360(flat_model, dataclasses.replace(EXACT, geom_groups=(0,)), np.random.default_rng(0))
  assert no_robot.scan(robot.data).hit_robot.sum() == 0


def test_range_limits(stairs_model):
  robot = _stand(stairs_model)
  full = Mid360(stairs_model, EXACT, np.random.default_rng(0)).scan(robot.data)
  cfg = dataclasses.replace(EXACT, min_range=1.0, max_range=3.0)
  scan = Mid360(stairs_model, cfg, np.random.default_rng(0)).scan(robot.data)
  r = np.linalg.norm(scan.points_world - scan.sensor_pos, axis=1)
  assert r.min() >= 1.0 and r.max() <= 3.0
  assert scan.hit_robot.sum() == 0  # the shoulders are closer than 1 m
  assert scan.n_no_hit > full.n_no_hit
  r_full = np.linalg.norm(full.points_world - full.sensor_pos, axis=1)
  assert r_full.min() >= 0.1 and r_full.max() <= 40.0
  assert scan.n_returns == int(((r_full >= 1.0) & (r_full <= 3.0)).sum())


def test_bench_lidar_keys():
  out = bench_lidar(n_frames=3, seed=0)
  for key in ("ms_median", "ms_p99", "rays_per_s", "returns_per_frame", "raycast_ms_median"):
    assert out[key] > 0
  assert out["rays_per_frame"] == 24000

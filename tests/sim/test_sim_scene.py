"""MuJoCo scene of a terrain spec: geoms match the exact height query, mid360 site, no mjlab import."""

from __future__ import annotations

import math
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from omnistair.perception.frames import quat_to_mat, rpy_to_quat
from omnistair.sim.scene import Mid360Mount, build_scene, terrain_geom_ids
from omnistair.terrain.heights import feature_height, height_at
from omnistair.terrain.spec import TerrainSpec
from omnistair.terrain.spec_file import parse_terrain

SPEC = parse_terrain({"features": [
  {"type": "stairs", "origin": [1.0, 0.0], "yaw": 0.3, "width": 1.5, "treads": [0.3, 0.25, 1.0],
   "risers": [0.15, 0.12, 0.17]},
  {"type": "stairs", "origin": [-3.0, 0.5], "yaw": 3.0, "width": 1.2, "treads": [0.3, 0.3, 1.0],
   "risers": [-0.15, -0.15, -0.15], "landing": 1.0},
  {"type": "slope", "origin": [0.0, 3.0], "yaw": 1.57, "length": 2.0, "width": 1.5, "angle": 0.2},
  {"type": "slope", "origin": [0.5, -3.0], "yaw": -1.2, "length": 2.0, "width": 1.5, "angle": -0.25},
  {"type": "box", "center": [3.0, 3.0], "size": [1.0, 0.6], "height": 0.2, "yaw": 0.5},
]}, name="scene_test")


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
  return build_scene(SPEC)


def _ray_down(model, data, xy: np.ndarray) -> np.ndarray:
  """Height of the first terrain hit straight down from z = 5 at each xy [N, 2] -> [N]."""
  group = np.array([1, 0, 0, 0, 0, 0], np.uint8)
  gid = np.zeros(1, np.int32)
  out = np.empty(len(xy))
  for i, (x, y) in enumerate(xy):
    out[i] = 5.0 - mujoco.mj_ray(model, data, np.array([x, y, 5.0]), np.array([0.0, 0.0, -1.0]), group, 1, -1, gid)
  return out


def test_ray_down_matches_height_at_on_every_feature(model):
  data = mujoco.MjData(model)
  mujoco.mj_kinematics(model, data)
  rng = np.random.default_rng(0)
  for f in SPEC.features:
    xy = rng.uniform(-6, 6, (20000, 2))
    inside = np.isfinite(feature_height(f, xy[:, 0], xy[:, 1]))
    xy = xy[inside][:150]
    assert len(xy) > 20, f
    # stay 2 mm away from edges (a ray exactly on an edge may hit either side)
    h0 = height_at(SPEC, xy[:, 0], xy[:, 1])
    ok = np.ones(len(xy), bool)
    for dx, dy in ((2e-3, 0), (-2e-3, 0), (0, 2e-3), (0, -2e-3)):
      ok &= np.abs(height_at(SPEC, xy[:, 0] + dx, xy[:, 1] + dy) - h0) < 0.02
    hit = _ray_down(model, data, xy[ok])
    np.testing.assert_allclose(hit, h0[ok], atol=1e-6, err_msg=str(f))
  # the ground between features
  xy = np.array([[-1.0, -1.0], [0.0, 0.0], [5.5, -5.5]])
  np.testing.assert_allclose(_ray_down(model, data, xy), 0.0, atol=1e-9)


def test_risers_are_vertical(model):
  """A horizontal ray at mid-riser height hits the riser exactly at its along-axis position."""
  data = mujoco.MjData(model)
  mujoco.mj_kinematics(model, data)
  f = SPEC.features[0]
  c, s = math.cos(f.yaw), math.sin(f.yaw)
  group = np.array([1, 0, 0, 0, 0, 0], np.uint8)
  gid = np.zeros(1, np.int32)
  heights = np.concatenate([[0.0], f.step_heights()])
  for k, u0 in enumerate(f.step_starts()):
    for frac in (0.1, 0.5, 0.9):
      z = heights[k] + frac * (heights[k + 1] - heights[k])
      for v in (-0.5, 0.0, 0.6):
        start_u = u0 - 0.2
        p = np.array([f.origin[0] + c * start_u - s * v, f.origin[1] + s * start_u + c * v, z])
        d = mujoco.mj_ray(model, data, p, np.array([c, s, 0.0]), group, 1, -1, gid)
        assert d == pytest.approx(0.2, abs=1e-9)


def test_terrain_geoms_are_static_group0(model):
  ids = terrain_geom_ids(model)
  names = {model.geom(i).name for i in ids}
  assert "ground" in names
  # stairs: 3 + 3 treads (one of the descending treads is at ground level: skipped), a landing
  assert {"terrain0_tread0", "terrain0_tread2", "terrain1_landing", "terrain2_slope", "terrain4_box"} <= names
  assert "terrain1_tread2" not in names  # descending flight ends at z = 0: the ground is there
  assert np.all(model.geom_group[ids] == 0)
  # the G1's own geoms keep mjlab's groups (2 visual, 3 collision)
  robot = model.geom_bodyid > 0
  assert set(np.unique(model.geom_group[robot])) <= {2, 3}


def test_mid360_site_pose(model):
  data = mujoco.MjData(model)
  mujoco.mj_kinematics(model, data)
  sid = model.site("mid360").id
  assert model.body(model.site_bodyid[sid]).name == "torso_link"
  np.testing.assert_allclose(model.site_pos[sid], (0.0002835, 0.00003, 0.428434))
  np.testing.assert_allclose(quat_to_mat(model.site_quat[sid]), quat_to_mat(rpy_to_quat(math.pi, 0.0511, 0.0)),
                             atol=1e-9)
  # upside-down: the sensor z axis points down in the world when the robot stands upright
  assert data.site_xmat[sid].reshape(3, 3)[2, 2] < -0.99


def test_custom_mount():
  m = build_scene(TerrainSpec(), Mid360Mount(xyz=(0.1, 0.0, 0.4), rpy=(0.0, 0.0, 0.0)))
  sid = m.site("mid360").id
  np.testing.assert_allclose(m.site_pos[sid], (0.1, 0.0, 0.4))
  np.testing.assert_allclose(m.site_quat[sid], (1, 0, 0, 0), atol=1e-12)
  with pytest.raises(ValueError, match="no_such_body"):
    build_scene(TerrainSpec(), Mid360Mount(body="no_such_body"))


def test_scene_does_not_import_mjlab_or_torch():
  code = ("import sys; from omnistair.sim.scene import build_scene; from omnistair.sim.lidar import Mid360; "
          "from omnistair.terrain.spec import TerrainSpec; build_scene(TerrainSpec()); "
          "bad = [m for m in ('mjlab', 'torch', 'warp') if m in sys.modules]; assert not bad, bad")
  subprocess.run([sys.executable, "-c", code], check=True, timeout=120)

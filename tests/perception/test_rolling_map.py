"""Rolling map: hand-worked answers on a flat plane, one step, decay, protection zone, bad input."""

import math
import threading
import time

import numpy as np
import pytest

from omnistair.grid import GRID
from omnistair.perception import snapshot
from omnistair.perception.frames import FootFrame
from omnistair.perception.rolling_map import RollingMap, RollingMapCfg

SENSOR = np.array([0.0, 0.0, 1.2])
BASE = np.array([0.0, 0.0, 0.78])


def plane_points(z_fn, n=20000, half=1.2, seed=0):
  rng = np.random.default_rng(seed)
  xy = rng.uniform(-half, half, size=(n, 2))
  return np.column_stack([xy, z_fn(xy[:, 0], xy[:, 1])])


def frame_at(x=0.0, y=0.0, z=0.0, yaw=0.0):
  return FootFrame(x, y, z, yaw)


def test_flat_plane_gives_its_height_everywhere():
  m = RollingMap()
  for k in range(3):
    m.fuse(plane_points(lambda x, y: np.full_like(x, 0.1), seed=k), SENSOR, BASE, 0.1 * (k + 1))
  lm = m.extract(frame_at(), 0.3)
  assert lm.coverage == 1.0
  np.testing.assert_allclose(lm.height, 0.1, atol=1e-5)


def test_one_step_of_known_height_in_foot_frame():
  m = RollingMap()
  step = lambda x, y: np.where(x >= 0.2, 0.15, 0.0)
  for k in range(3):
    m.fuse(plane_points(step, seed=k), SENSOR, BASE, 0.1 * (k + 1))
  lm = m.extract(frame_at(z=0.0), 0.3)
  xs = GRID.x_centers()
  assert np.all(lm.height[xs > 0.2 + 0.025] > 0.149)
  assert np.all(np.abs(lm.height[xs < 0.2 - 0.025]) < 1e-6)
  # The same map seen from a frame yawed by 180 deg mirrors the step to the rear.
  lm2 = m.extract(frame_at(yaw=math.pi), 0.3)
  assert np.all(lm2.height[xs < -0.2 - 0.025] > 0.149)
  assert np.all(np.abs(lm2.height[xs > -0.2 + 0.025]) < 1e-6)


def test_single_outlier_does_not_change_a_cell():
  m = RollingMap()
  for k in range(3):
    m.fuse(plane_points(lambda x, y: np.zeros_like(x), seed=k), SENSOR, BASE, 0.1 * (k + 1))
  x0, y0 = GRID.x_centers()[5], GRID.y_centers()[7]
  m.fuse(np.array([[x0, y0, 0.6]]), SENSOR, BASE, 0.4)
  lm = m.extract(frame_at(), 0.4)
  assert abs(lm.height[5, 7]) < 1e-6


def test_points_decay_and_are_removed_outside_protection_zone():
  cfg = RollingMapCfg(tau=0.5, min_confidence=0.05)
  m = RollingMap(cfg)
  m.fuse(plane_points(lambda x, y: np.zeros_like(x)), SENSOR, BASE, 0.1)
  young = m.extract(frame_at(), 0.2)
  assert young.coverage == 1.0
  old = m.extract(frame_at(), 0.1 + m.max_age + 0.01)
  xy = GRID.centers_xy()
  inside = np.hypot(xy[..., 0], xy[..., 1]) < cfg.protect_radius - 0.04
  outside = np.hypot(xy[..., 0], xy[..., 1]) > cfg.protect_radius + 0.04
  assert old.valid[inside].all(), "protected cells must survive"
  assert old.invalid[outside].all(), "aged cells must be removed"


def test_protection_zone_survives_stepping_in_place_with_no_returns_below():
  cfg = RollingMapCfg(tau=0.3)
  m = RollingMap(cfg)
  m.fuse(plane_points(lambda x, y: np.zeros_like(x)), SENSOR, BASE, 0.1)
  # 10 s of frames that see only far terrain (a blind zone under the robot)
  far = plane_points(lambda x, y: np.zeros_like(x), half=3.0)
  far = far[np.hypot(far[:, 0], far[:, 1]) > 1.5]
  for k in range(100):
    m.fuse(far, SENSOR, BASE, 0.2 + 0.1 * k)
  lm = m.extract(frame_at(), 10.2)
  xy = GRID.centers_xy()
  assert lm.valid[np.hypot(xy[..., 0], xy[..., 1]) < cfg.protect_radius - 0.04].all()
  assert lm.info["confidence"][np.hypot(xy[..., 0], xy[..., 1]) < cfg.protect_radius - 0.04].min() == 1.0


def test_bad_input_is_dropped_and_counted():
  m = RollingMap()
  pts = plane_points(lambda x, y: np.zeros_like(x), n=20000)
  pts[:10] = np.nan
  pts[10:20, 2] = np.inf
  pts[20:30] = SENSOR + np.array([50.0, 0, 0])  # beyond max range
  pts[30:40] = SENSOR  # closer than min range
  m.fuse(pts, SENSOR, BASE, 1.0)
  assert m.stats["dropped_nonfinite"] == 20
  assert m.stats["dropped_range"] == 20
  assert m.fuse(np.empty((0, 3)), SENSOR, BASE, 1.1)["status"] == "ok"
  assert m.stats["empty_frames"] == 1
  assert m.fuse(pts, SENSOR, BASE, 1.1)["status"] == "stale"  # repeated timestamp
  assert m.fuse(pts, SENSOR, BASE, 0.5)["status"] == "stale"  # backwards
  assert m.stats["stale_frames"] == 2
  assert m.fuse(pts, None, BASE, 1.2)["status"] == "no_pose"
  assert m.fuse(pts, SENSOR, np.array([np.nan, 0, 0]), 1.2)["status"] == "no_pose"
  assert m.stats["no_pose_frames"] == 2
  assert m.fuse(np.zeros((5, 2)), SENSOR, BASE, 1.2)["status"] == "bad_shape"
  assert m.fuse("garbage", SENSOR, BASE, 1.3)["status"] == "bad_shape"
  assert m.stats["bad_frames"] == 2
  lm = m.extract(FootFrame(float("nan"), 0.0, 0.0, 0.0), 1.3)
  assert lm.coverage == 0.0 and lm.info["status"] == "no_pose"
  assert m.extract(frame_at(), 1.3).coverage == 1.0  # the map itself is intact


def test_huge_cloud_is_decimated_not_crashed():
  m = RollingMap(RollingMapCfg(max_points_per_frame=200_000))
  pts = plane_points(lambda x, y: np.zeros_like(x), n=1_000_000, half=3.0)
  m.fuse(pts, SENSOR, BASE, 0.1)  # its time is `omnistair bench`'s business, not a test's
  assert m.stats["decimated_points"] == 800_000
  assert m.extract(frame_at(), 0.1).coverage == 1.0


def test_teleport_reanchors_the_map():
  m = RollingMap()
  m.fuse(plane_points(lambda x, y: np.full_like(x, 0.3)), SENSOR, BASE, 0.1)
  jump = np.array([5.0, 0.0, 0.0])
  far_plane = plane_points(lambda x, y: np.zeros_like(x)) + jump
  m.fuse(far_plane, SENSOR + jump, BASE + jump, 0.2)
  assert m.stats["resets"] == 1
  lm = m.extract(frame_at(x=5.0), 0.2)
  np.testing.assert_allclose(lm.height[lm.valid], 0.0, atol=1e-6)
  assert m.extract(frame_at(x=0.0), 0.2).coverage == 0.0  # the old place was forgotten


def test_window_scrolls_and_memory_is_fixed():
  m = RollingMap()
  mem0 = m.memory_bytes()
  for k in range(60):  # walk 12 m through an 8 m window
    off = np.array([0.2 * k, 0.0, 0.0])
    m.fuse(plane_points(lambda x, y: np.zeros_like(x), n=3000, seed=k) + off, SENSOR + off, BASE + off, 0.1 * (k + 1))
  lm = m.extract(frame_at(x=0.2 * 59), 6.0)
  assert lm.coverage > 0.95
  assert m.memory_bytes() - mem0 < 2_000_000  # only the snapshot comes on top of fixed storage


def test_extraction_never_waits_on_fusion_lock():
  m = RollingMap()
  m.fuse(plane_points(lambda x, y: np.zeros_like(x)), SENSOR, BASE, 0.1)
  out = []
  with m._lock:  # a fusion "in progress", held until the extraction has returned
    th = threading.Thread(target=lambda: out.append(m.extract(frame_at(), 0.15)))
    th.start()
    th.join(timeout=60.0)  # a hang guard, not a latency bound: an extraction waiting on the lock never returns
    assert not th.is_alive(), "the extraction waited on the fusion lock"
  th.join()
  assert out[0].coverage == 1.0


def test_concurrent_fusion_and_extraction_have_no_torn_reads():
  # Each fusion overwrites every slot with one height (merge everything, no averaging), so a
  # consistent snapshot holds exactly one height; a torn read would mix two.
  cfg = RollingMapCfg(merge_dz=10.0, max_merge_count=1, slots_per_column=1)
  m = RollingMap(cfg)
  base_pts = plane_points(lambda x, y: np.zeros_like(x), n=40000, half=1.0)
  # make every column of the extraction area receive points: a dense regular lattice
  g = np.arange(-1.0, 1.0, 0.0125) + 0.006
  xx, yy = np.meshgrid(g, g, indexing="ij")
  lattice = np.column_stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)])
  pts_all = np.vstack([base_pts, lattice])
  stop = threading.Event()
  errors = []

  def fuser():
    k = 0
    while not stop.is_set():
      k += 1
      p = pts_all.copy()
      p[:, 2] = 0.001 * (k % 500)  # stays > 0.7 m from the sensor, so every point is in range
      m.fuse(p, SENSOR, BASE, 0.01 * k)

  th = threading.Thread(target=fuser)
  th.start()
  n, versions = 0, set()
  try:
    # ends on counts: 100 reads spread over at least 10 fusions (the deadline only stops a hung test)
    deadline = time.monotonic() + 120.0
    while (n < 100 or len(versions) < 10) and time.monotonic() < deadline:
      lm = m.extract(frame_at(), 0.0)
      if lm.info.get("status") != "ok":
        continue
      vals = np.unique(lm.height[lm.valid])
      if vals.size != 1:
        errors.append(vals)
      versions.add(lm.info["version"])
      n += 1
  finally:
    stop.set()
    th.join()
  assert n >= 100 and len(versions) >= 10
  assert not errors, f"torn reads: {errors[:3]}"


def test_extra_columns_such_as_intensity_are_ignored():
  m = RollingMap()
  pts = plane_points(lambda x, y: np.full_like(x, 0.2))
  m.fuse(np.column_stack([pts, np.full(len(pts), 55.0)]).astype(np.float32), SENSOR, BASE, 0.1)
  lm = m.extract(frame_at(), 0.1)
  assert lm.coverage == 1.0
  np.testing.assert_allclose(lm.height, 0.2, atol=1e-6)


def test_cell_offset_is_the_centroid_of_the_chosen_returns_off_the_cell_centre():
  m = RollingMap()
  for k in range(3):
    m.fuse(plane_points(lambda x, y: np.full_like(x, 0.1), seed=k), SENSOR, BASE, 0.1 * (k + 1))
  off = m.extract(frame_at(), 0.3).info["cell_offset"]
  assert off.dtype == np.float32 and off.shape == GRID.shape + (2,)
  # a uniformly seen plane: centroids near the centres, but for the sampling noise of a few returns per column
  assert np.abs(off).mean() < 0.05 and np.abs(off).max() < 0.25
  # returns at one spot only, a quarter cell forward and a quarter cell right of the centre of the
  # cell [0.20, 0.25) x [0.00, 0.05): offset (+0.25, -0.25) cells there, 0 in every (invalid) other cell
  one = m.extract(frame_at(x=5.0), 0.3)
  assert (one.info["cell_offset"] == 0).all()
  m2 = RollingMap()
  spot = np.tile([0.2375, 0.0125, 0.1], (10, 1))
  m2.fuse(spot, SENSOR, BASE, 0.1)
  lm = m2.extract(frame_at(), 0.1)
  i = int(np.flatnonzero(np.isclose(GRID.x_centers(), 0.225))[0])
  j = int(np.flatnonzero(np.isclose(GRID.y_centers(), 0.025))[0])
  np.testing.assert_allclose(lm.info["cell_offset"][i, j], [0.25, -0.25], atol=1e-5)
  assert (~lm.invalid).sum() == 1 and (np.delete(lm.info["cell_offset"].reshape(-1, 2), i * GRID.ny + j, 0) == 0).all()
  # a riser inside the cell [0.20, 0.25) on the upper side of its centre's line: the upper level is
  # chosen, and its returns lie on the riser's far side of the centre (about +0.075 cells on average
  # over the row for uniform returns, more where few columns hold supported returns)
  m3 = RollingMap()
  step = lambda x, y: np.where(x >= 0.215, 0.15, 0.0)
  for k in range(3):
    m3.fuse(plane_points(step, seed=k), SENSOR, BASE, 0.1 * (k + 1))
  off3 = m3.extract(frame_at(), 0.3).info["cell_offset"]
  assert 0.05 < off3[i, :, 0].mean() < 0.2 and abs(np.delete(off3[..., 0], i, 0).mean()) < 0.02


def test_level_statistic_picks_the_tread_under_the_cell_centre():
  from omnistair.perception.cell_statistics import level_statistic

  # One cell centred at (0.025, 0.025): lower tread x < 0.015 (z = 0), upper tread beyond (z = 0.15),
  # riser face points at x = 0.015. The centre is on the upper tread; the median of the heights
  # lands on the face, the nearest-centroid level does not.
  xs = np.linspace(0.001, 0.049, 25)
  gx, gy = np.meshgrid(xs, xs, indexing="ij")
  gx, gy = gx.ravel(), gy.ravel()
  z = np.where(gx < 0.015, 0.0, 0.15)
  face_y = np.linspace(0.001, 0.049, 40)
  face_z = np.tile(np.linspace(0.01, 0.14, 8), 5)
  h = np.concatenate([z, face_z])
  px = np.concatenate([gx, np.full(40, 0.015)])
  py = np.concatenate([gy, face_y])
  assert level_statistic(h.copy(), px.copy(), py.copy(), 0.025, 0.025, 0.03)[0] == pytest.approx(0.15)  # sorts in place
  # the riser moved past the centre: now the lower tread holds it
  z2 = np.where(gx < 0.035, 0.0, 0.15)
  h2 = np.concatenate([z2, face_z])
  px2 = np.concatenate([gx, np.full(40, 0.035)])
  assert level_statistic(h2, px2, py.copy(), 0.025, 0.025, 0.03)[0] == pytest.approx(0.0)
  assert level_statistic(np.array([0.2]), np.array([0.0]), np.array([0.0]), 0.025, 0.025, 0.03) == (0.2, 0.0, 0.0)
  # two levels of two points: the nearer one's median (the mean of its two heights)
  h3, x3, y3 = np.array([0.31, 0.0, 0.3, 0.01]), np.array([0.03, 0.0, 0.03, 0.0]), np.full(4, 0.025)
  assert level_statistic(h3, x3, y3, 0.025, 0.025, 0.03) == pytest.approx((0.305, 0.03, 0.025))  # and its centroid
  assert list(h3) == [0.0, 0.01, 0.3, 0.31] and list(x3) == [0.0, 0.0, 0.03, 0.03]  # sorted together


def test_level_statistic_fixes_a_riser_inside_a_cell_that_the_median_misses():
  # Riser at x = 0.015, inside the cell [0, 0.05) whose centre (0.025) is on the upper tread;
  # the riser face is sampled too (about 1 return per 2.5 cm storage column and frame).
  rng = np.random.default_rng(3)
  step = lambda x, y: np.where(x >= 0.015, 0.15, 0.0)
  maps = {}
  for stat in ("median", "level"):
    m = RollingMap(RollingMapCfg(cell_statistic=stat))
    for k in range(3):
      face = np.column_stack([np.full(300, 0.015), rng.uniform(-1.2, 1.2, 300), rng.uniform(0.0, 0.15, 300)])
      m.fuse(np.vstack([plane_points(step, seed=k), face]), SENSOR, BASE, 0.1 * (k + 1))
    maps[stat] = m.extract(frame_at(), 0.3).height
  i = int(np.flatnonzero(np.isclose(GRID.x_centers(), 0.025))[0])
  err = {k: np.abs(v[i] - 0.15) for k, v in maps.items()}  # ground truth at the centres: 0.15
  assert err["median"].mean() > 0.03  # the face points pull the median down the riser
  assert err["level"].mean() < 0.01 and err["level"].mean() < err["median"].mean() / 4
  # away from the riser both statistics are exact
  xs = GRID.x_centers()
  far = (xs < -0.05) | (xs > 0.1)
  np.testing.assert_allclose(maps["level"][far], maps["median"][far], atol=1e-6)


def test_unknown_cell_statistic_is_a_clear_error():
  with pytest.raises(ValueError, match="cell_statistic"):
    RollingMapCfg(cell_statistic="mean")


@pytest.mark.parametrize("dx,dy,z,inside", [
  (0.75, 0.0, 0.78, True),  # on the rim, at the base height
  (0.0, 0.0, 0.78 - 1.3, True),  # on the axis, at the bottom
  (0.6, 0.45, 0.0, True),  # 0.6^2 + 0.45^2 = 0.5625 = 0.75^2: on the rim
  (0.6, 0.46, 0.0, False),  # just outside the rim
  (0.0, 0.0, 0.79, False),  # above the base
  (0.0, 0.0, 0.78 - 1.31, False),  # below the zone
])
def test_the_protection_zone_is_the_closed_cylinder_under_the_base(dx, dy, z, inside):
  assert snapshot.in_protection_zone(dx, dy, z, 0.78, 0.75 ** 2, 1.3) == inside

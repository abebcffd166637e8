"""The rolling map's terrain band (structure overhead is dropped) and its 'top' cell statistic, hand-worked."""

import numpy as np
import pytest

from omnistair.perception import kernels
from omnistair.perception.frames import FootFrame
from omnistair.perception.rolling_map import RollingMap, RollingMapCfg

SENSOR = np.array([0.0, 0.0, 1.2])
BASE = np.array([0.0, 0.0, 0.78])  # soles at z = 0 with the default base_height 0.78


def plane(z, n=20000, half=1.2, seed=0):
  rng = np.random.default_rng(seed)
  xy = rng.uniform(-half, half, size=(n, 2))
  return np.column_stack([xy, np.full(n, z)])


@pytest.mark.parametrize("dx,dy,rise,above", [
  (0.0, 0.0, 0.29, False),  # at the base: the band is 0.3 m high
  (0.0, 0.0, 0.31, True),
  (0.6, 0.8, 1.19, False),  # d = 1.0: 0.3 + 0.9 * 1.0 = 1.2
  (0.6, 0.8, 1.21, True),
  (0.0, 0.0, -5.0, False),  # far below: kept (a stairwell below is terrain)
])
def test_the_band_is_a_cone_over_the_soles(dx, dy, rise, above):
  assert kernels.above_terrain_band(dx, dy, rise, 0.3, 0.9 ** 2) == above


def test_no_band_keeps_every_height():
  assert not kernels.above_terrain_band(0.0, 0.0, 1e6, np.inf, 0.81)


def fuse_hall(cfg):
  """A floor at z = 0 under a roof at 5 m, with a table top at 0.75 m over x in [0.2, 0.4] (near the robot)."""
  m = RollingMap(cfg)
  rng = np.random.default_rng(1)
  for k in range(3):
    floor = plane(0.0, seed=k)
    roof = plane(5.0, n=8000, half=3.0, seed=10 + k)
    table = np.column_stack([rng.uniform(0.2, 0.4, 500), rng.uniform(-0.2, 0.2, 500), np.full(500, 0.75)])
    m.fuse(np.vstack([floor, roof, table]), SENSOR, BASE, 0.1 * (k + 1))
  return m


def test_the_roof_and_a_table_near_the_robot_never_enter_the_map():
  m = fuse_hall(RollingMapCfg())
  lm = m.extract(FootFrame(0.0, 0.0, 0.0, 0.0), 0.3)
  assert lm.coverage == 1.0
  np.testing.assert_allclose(lm.height, 0.0, atol=1e-6)  # the floor under the table too
  # 3 x 8000 roof returns; the table at d <= hypot(0.4, 0.2) = 0.45 m is above 0.3 + 0.9 * 0.45 = 0.70 m
  assert m.stats["dropped_overhead"] == 3 * 8000 + 3 * 500 and m.stats["dropped_outside"] == 0
  no_band = fuse_hall(RollingMapCfg(max_rise=None))
  assert no_band.stats["dropped_overhead"] == 0
  assert (no_band.extract(FootFrame(0.0, 0.0, 0.0, 0.0), 0.3).height > 0.5).any()


def test_the_band_follows_the_robot_up_the_stairs():
  # the same roof-free floor 0.5 m higher, with the base 0.5 m higher: nothing is dropped
  m = RollingMap()
  for k in range(3):
    m.fuse(plane(0.5, seed=k), SENSOR + [0, 0, 0.5], BASE + [0, 0, 0.5], 0.1 * (k + 1))
  assert m.stats["dropped_overhead"] == 0
  np.testing.assert_allclose(m.extract(FootFrame(0.0, 0.0, 0.5, 0.0), 0.3).height, 0.0, atol=1e-6)


def test_band_config_is_checked():
  for bad in ({"max_rise": -0.1}, {"max_rise": float("nan")}, {"max_rise_slope": -1.0},
              {"base_height": float("inf")}, {"top_min_points": 0}, {"top_centre_radius": -0.1}):
    with pytest.raises(ValueError, match=next(iter(bad))):
      RollingMapCfg(**bad)


def levels(cells, nx=3, ny=3):
  """lv [nx, ny, 4, 4], nlv [nx, ny] from {(i, j): [(height, x, y, count), ...]} (lowest level first)."""
  lv = np.zeros((nx, ny, 4, 4))
  nlv = np.zeros((nx, ny), np.int64)
  for (i, j), rows in cells.items():
    lv[i, j, :len(rows)] = rows
    nlv[i, j] = len(rows)
  return lv, nlv


# A 3 x 3 grid of 0.05 m cells from (0, 0): the centre cell (1, 1) is centred at (0.075, 0.075).
R = 0.05
CENTRE_R2 = (0.25 * R) ** 2


def test_split_levels_and_the_nearest_level():
  h, px, py = np.array([0.31, 0.0, 0.3, 0.01]), np.array([0.03, 0.0, 0.03, 0.0]), np.full(4, 0.025)
  lv = np.empty((4, 4))
  assert kernels.split_levels(h, px, py, 0.03, lv) == 2
  np.testing.assert_allclose(lv[:2], [[0.005, 0.0, 0.025, 2], [0.305, 0.03, 0.025, 2]])
  assert list(h) == [0.0, 0.01, 0.3, 0.31] and list(px) == [0.0, 0.0, 0.03, 0.03]  # sorted together
  assert kernels.nearest_level(lv, 2, 0.025, 0.025) == 1  # 0.005 m from the centre against 0.025 m


def test_top_reads_a_grating_bar_at_the_cell_edge_that_every_neighbour_holds():
  # centre cell: the floor seen through the gaps (-0.08, centred) and one bar at its edge (0.36, 0.02 m off)
  floor, bars = (-0.08, 0.075, 0.075, 6), (0.36, 0.052, 0.075, 3)
  cells = {(1, 1): [floor, (0.36, 0.052, 0.075, 3)]}
  for i, j in ((0, 1), (2, 1), (1, 0), (1, 2)):
    cells[(i, j)] = [floor, bars]
  lv, nlv = levels(cells)
  assert kernels.top_levels(lv, nlv, 0.0, 0.0, R, CENTRE_R2, 2, 0.03)[1, 1] == 1
  # 'level' reads the floor: its centroid is the nearer
  assert kernels.nearest_level(lv[1, 1], 2, 0.075, 0.075) == 0
  # a single return is never the top (min_points 2), nor a level one neighbour lacks
  cells[(1, 1)] = [floor, (0.36, 0.052, 0.075, 1)]
  assert kernels.top_levels(*levels(cells), 0.0, 0.0, R, CENTRE_R2, 2, 0.03)[1, 1] == 0
  cells[(1, 1)] = [floor, bars]
  cells[(0, 1)] = [floor]
  assert kernels.top_levels(*levels(cells), 0.0, 0.0, R, CENTRE_R2, 2, 0.03)[1, 1] == 0


def test_top_keeps_the_tread_under_the_centre_at_a_solid_nosing():
  # riser across the centre cell at x = 0.09: lower tread (0.0) over most of it, centroid 0.07; a sliver of
  # the upper tread (0.15) at x 0.09-0.1, centroid 0.095 = 0.4 cells off. Below the riser (i = 0) only the
  # lower tread, above it (i = 2) only the upper, beside it (j = 0, 2) the same two levels.
  lower, upper = (0.0, 0.07, 0.075, 12), (0.15, 0.095, 0.075, 4)
  cells = {(1, 1): [lower, upper], (0, 1): [(0.0, 0.025, 0.075, 16)], (2, 1): [(0.15, 0.125, 0.075, 16)],
           (1, 0): [lower, upper], (1, 2): [lower, upper]}
  assert kernels.top_levels(*levels(cells), 0.0, 0.0, R, CENTRE_R2, 2, 0.03)[1, 1] == 0
  # the riser moved to x = 0.06: the upper tread is centred (centroid 0.08) and is read
  cells[(1, 1)] = [(0.0, 0.055, 0.075, 4), (0.15, 0.08, 0.075, 12)]
  assert kernels.top_levels(*levels(cells), 0.0, 0.0, R, CENTRE_R2, 2, 0.03)[1, 1] == 1
  # a level below the nearest is never read
  cells[(1, 1)] = [(-0.3, 0.075, 0.075, 8), (0.0, 0.075, 0.075, 8)]
  assert kernels.top_levels(*levels(cells), 0.0, 0.0, R, CENTRE_R2, 2, 0.03)[1, 1] == 1


def test_a_fused_grating_reads_its_bar_tops():
  # Bars 5 mm wide every 30 mm (along y) at 0.18 m over a floor at 0 seen through the gaps.
  rng = np.random.default_rng(5)
  maps = {}
  for stat in ("top", "level"):
    m = RollingMap(RollingMapCfg(cell_statistic=stat))
    for k in range(10):  # 1 s of frames: with 4 some cells' bars have fewer than two returns
      x = rng.uniform(-1.2, 1.2, 40000)
      y = rng.uniform(-1.2, 1.2, 40000)
      on_bar = np.mod(x, 0.03) < 0.005
      m.fuse(np.column_stack([x, y, np.where(on_bar, 0.18, 0.0)]), SENSOR, BASE, 0.1 * (k + 1))
    maps[stat] = m.extract(FootFrame(0.0, 0.0, 0.0, 0.0), 1.0)
  top, level = maps["top"], maps["level"]
  assert top.coverage == 1.0
  assert np.abs(top.height - 0.18).max() < 0.005
  assert (np.abs(level.height - 0.18) > 0.1).mean() > 0.2  # the floor through the gaps in many cells

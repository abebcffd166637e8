"""The rolling map's terrain band (structure overhead is dropped) and its 'top' cell statistic, hand-worked."""

from functools import partial

import numpy as np
import pytest

import level_tables
from floating_cells import ALL, drop, floating_grid

from omnistair.perception import cell_statistics, fusion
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
  assert fusion.above_terrain_band(dx, dy, rise, 0.3, 0.9 ** 2) == above


def test_no_band_keeps_every_height():
  assert not fusion.above_terrain_band(0.0, 0.0, 1e6, np.inf, 0.81)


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
              {"base_height": float("inf")}):
    with pytest.raises(ValueError, match=next(iter(bad))):
      RollingMapCfg(**bad)


levels = partial(level_tables.levels, n=3)
top_height = partial(level_tables.top_height, n=3)  # a 3 x 3 grid, centre (1, 1) at 0.075


def test_split_levels_and_the_nearest_level():
  h, px, py = np.array([0.31, 0.0, 0.3, 0.01]), np.array([0.03, 0.0, 0.03, 0.0]), np.full(4, 0.025)
  lv = np.empty((4, cell_statistics.LEVEL_FIELDS))
  assert cell_statistics.split_levels(h, px, py, 0.025, 0.025, 0.03, lv) == 2
  # quadrant bits (x >= 0.025) + 2 (y >= 0.025): both levels lie at y = 0.025, x 0 -> bit 2, x 0.03 -> bit 3
  np.testing.assert_allclose(lv[:2], [[0.005, 0.0, 0.025, 2, 4, 0.01], [0.305, 0.03, 0.025, 2, 8, 0.01]])  # span last
  assert list(h) == [0.0, 0.01, 0.3, 0.31] and list(px) == [0.0, 0.0, 0.03, 0.03]  # sorted together
  assert cell_statistics.nearest_level(lv, 2, 0.025, 0.025) == 1  # 0.005 m from the centre against 0.025 m


FLOOR = (-0.08, 0.075, 0.075, 6, ALL)  # the floor seen through a grating's gaps, over the whole cell
BARS = (0.36, 0.052, 0.075, 3, 0b1010)  # one bar at the cell's +x edge: quadrants with x >= cx only
NEIGHBOURS = [(a, b) for a in range(3) for b in range(3) if (a, b) != (1, 1)]


def test_top_reads_a_grating_bar_over_the_floor_that_the_neighbours_hold_too():
  supported = {c: [FLOOR] for c in [(1, 1)] + NEIGHBOURS}  # the bars seen once: single returns only
  every = {c: [FLOOR, BARS] for c in [(1, 1)] + NEIGHBOURS}
  assert top_height(supported, every) == pytest.approx(0.36)
  assert cell_statistics.nearest_level(levels(every)[0][1, 1], 2, 0.075, 0.075) == 0  # 'level' reads the floor
  # one neighbour may have missed the bars (7 of 8 hold both heights), two may not
  every[(0, 2)] = [FLOOR]
  assert top_height(supported, every) == pytest.approx(0.36)
  every[(2, 0)] = [FLOOR]
  assert top_height(supported, every) == pytest.approx(-0.08)
  # unless the bars span the cell: a supported level at their height in all four quadrants
  supported[(1, 1)] = [FLOOR, (0.36, 0.075, 0.075, 4, ALL)]
  assert top_height(supported, every) == pytest.approx(0.36)
  # of at least two points
  every[(1, 1)] = [FLOOR, BARS[:3] + (1, ALL)]
  assert top_height(supported, every) == pytest.approx(-0.08)
  # at the grid's corner three neighbours are inside: all three must hold both heights
  corner = {c: [FLOOR, BARS] for c in [(0, 0), (0, 1), (1, 0), (1, 1)]}
  assert top_height({c: [FLOOR] for c in corner}, corner, 0, 0) == pytest.approx(0.36)
  corner[(1, 1)] = [FLOOR]
  assert top_height({c: [FLOOR] for c in corner}, corner, 0, 0) == pytest.approx(-0.08)


def test_top_keeps_the_tread_under_the_centre_at_a_solid_nosing():
  # riser across the centre cell at x = 0.09: the lower tread (0.0) over most of it, centroid 0.07; a sliver
  # of the upper tread (0.15) at x 0.09-0.1, centroid 0.095, in the +x quadrants only. The cells below the
  # riser (i = 0) hold only the lower tread, those above it (i = 2) only the upper, those beside it both.
  lower, upper = (0.0, 0.07, 0.075, 12, ALL), (0.15, 0.095, 0.075, 4, 0b1010)
  cells = {(1, 1): [lower, upper], (1, 0): [lower, upper], (1, 2): [lower, upper]}
  for b in range(3):
    cells[(0, b)] = [(0.0, 0.025, 0.025 + 0.05 * b, 16, ALL)]
    cells[(2, b)] = [(0.15, 0.125, 0.025 + 0.05 * b, 16, ALL)]
  assert top_height(cells, cells) == pytest.approx(0.0)
  # the riser moved to x = 0.06: the upper tread covers the centre and all four quadrants, and is read
  cells[(1, 1)] = [(0.0, 0.055, 0.075, 4, 0b0101), (0.15, 0.08, 0.075, 12, ALL)]
  assert top_height(cells, cells) == pytest.approx(0.15)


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


def test_a_table_top_the_robot_cannot_step_onto_reads_the_floor_beneath():
  table = (0.75, [(0.0, 4, ALL, 0.01), (0.75, 8, ALL, 0.01)])  # the floor seen under it, and its top
  cells = {(4, j): table for j in range(5)}
  read, lv, nlv = floating_grid(cells)
  assert drop(read, lv, nlv) == 5 and np.all(read[4, :, 0] == 0.0)
  # a leg under it (returns all the way up: a tall level) is no step up to it
  cells[(3, 2)] = (0.37, [(0.37, 20, 0b0001, 0.7)])
  read, lv, nlv = floating_grid(cells)
  assert drop(read, lv, nlv) == 5
  # with nothing seen beneath it, the same top next to a cell that read the floor is unknown (NaN: invalid)
  cells[(4, 0)] = (0.75, [(0.75, 8, ALL, 0.01)])
  read, lv, nlv = floating_grid(cells)
  assert drop(read, lv, nlv) == 5 and np.isnan(read[4, 0, 0])


def test_a_grated_flight_is_reached_tread_by_tread_even_where_a_cell_reads_the_floor_through_it():
  # rows 3 and 4: treads at 0.18 and 0.36 over the floor seen through them; (3, 2) reads the floor but holds
  # the bars (flat, 4 points in 2 quadrants); (4, 2) can only be reached through it
  tread = lambda h: (h, [(0.0, 6, ALL, 0.01), (h, 6, ALL, 0.01)])
  cells = {(3, j): tread(0.18) for j in range(5)} | {(4, j): tread(0.36) for j in range(5)}
  cells.update({(3, j): (0.0, [(0.0, 6, ALL, 0.01)]) for j in (0, 1, 3, 4)})  # floor beside the flight
  cells.update({(4, j): (0.0, [(0.0, 6, ALL, 0.01)]) for j in (0, 1, 3, 4)})
  cells[(3, 2)] = (0.0, [(0.0, 6, ALL, 0.01), (0.18, 4, 0b0011, 0.01)])
  read, lv, nlv = floating_grid(cells)
  assert drop(read, lv, nlv) == 0 and read[4, 2, 0] == 0.36
  # the same bars seen once in that cell (two points) do not make a surface: the tread above is cut off
  cells[(3, 2)] = (0.0, [(0.0, 6, ALL, 0.01), (0.18, 2, 0b0011, 0.01)])
  read, lv, nlv = floating_grid(cells)
  assert drop(read, lv, nlv) == 1 and read[4, 2, 0] == 0.0


def test_no_measured_cell_under_the_robot_seeds_from_the_nearest_ring():
  """The 3 x 3 cells around the feet unmeasured (the sensor has not seen the ground there yet): the seed radius
  grows by 0.05 m until a cell gives a seed, here the floor cells 0.1 m from the origin; the table top beside the
  corner reads the floor beneath it as with a seed at the feet."""
  read, lv, nlv = floating_grid({(4, 0): (0.75, [(0.0, 4, ALL, 0.01), (0.75, 8, ALL, 0.01)])})
  nlv[1:4, 1:4] = 0
  assert drop(read, lv, nlv) == 1 and read[4, 0, 0] == 0.0


def test_no_seed_anywhere_changes_nothing():
  """No level within a step (0.3 m) of the support height in any measured cell (every cell 0.5 m up, one with a
  top 0.75 m over it): nothing to reach, nothing changes."""
  read, lv, nlv = floating_grid({(4, 0): (1.25, [(0.5, 4, ALL, 0.01), (1.25, 8, ALL, 0.01)])})
  for i in range(5):
    for j in range(5):
      if (i, j) != (4, 0):
        read[i, j, 0], lv[i, j, 0, 0] = 0.5, 0.5
  nlv[1:4, 1:4] = 0
  assert drop(read, lv, nlv) == 0 and read[4, 0, 0] == 1.25


def test_floating_step_config_is_checked():
  for bad in (0.0, -0.1, float("nan")):
    with pytest.raises(ValueError, match="floating_step"):
      RollingMapCfg(floating_step=bad)
  assert RollingMapCfg(floating_step=None).floating_step is None

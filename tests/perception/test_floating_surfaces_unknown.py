"""Floating surfaces (tables, rails) over a floor seen sparsely or not at all beneath them, hand-worked."""

import numpy as np

from floating_cells import ALL, drop, floating_grid

TOP = (0.75, 8, ALL, 0.01)
FLOOR = (0.0, 8, ALL, 0.01)


def test_a_stray_return_or_two_between_the_floor_and_a_table_top_is_no_face():
  # the table's row 4 holds the floor, a stray return 3 cm over it (not a surface: one quadrant) and the top
  for count, dropped in ((1, 5), (2, 5), (3, 0)):
    stray = (0.035, count, 0b0001, 0.0)
    read, lv, nlv = floating_grid({(4, j): (0.75, [FLOOR, stray, TOP]) for j in range(5)})
    assert drop(read, lv, nlv) == dropped
    assert np.all(read[4, :, 0] == (0.0 if dropped else 0.75))


def test_a_floor_seen_by_two_returns_beneath_reads_the_floor_it_continues():
  # two returns of the floor under the table (one quadrant: no surface of their own), the floor beside it reached
  sparse = (0.01, 2, 0b0001, 0.0)
  read, lv, nlv = floating_grid({(4, j): (0.75, [sparse, TOP]) for j in range(5)})
  assert drop(read, lv, nlv) == 5 and np.allclose(read[4, :, 0], 0.01)
  # 4 cm off the floor beside it (more than the 3 cm level gap): not the same floor, the top stays
  read, lv, nlv = floating_grid({(4, j): (0.75, [(0.04, 2, 0b0001, 0.0), TOP]) for j in range(5)})
  assert drop(read, lv, nlv) == 0 and np.all(read[4, :, 0] == 0.75)


def test_a_table_top_with_nothing_seen_beneath_it_is_unknown_where_it_goes_on_from_a_dropped_cell():
  # 7 x 7 grid: row 5 the table's edge over the seen floor, row 6 its middle (only the top seen); (6, 0) holds a
  # top 7 cm higher (more than twice the 3 cm level gap: not the same surface) and (6, 6) nothing at all
  cells = {(5, j): (0.75, [FLOOR, TOP]) for j in range(7)}
  cells |= {(6, j): (0.75, [TOP]) for j in range(1, 6)}
  cells[(6, 0)] = (0.82, [(0.82, 8, ALL, 0.01)])
  read, lv, nlv = floating_grid(cells, n=7)
  nlv[6, 6] = 0
  assert drop(read, lv, nlv) == 7 + 5
  assert np.all(read[5, :, 0] == 0.0)
  assert np.all(np.isnan(read[6, 1:6, 0]))  # unknown: the rasterization leaves them invalid
  assert read[6, 0, 0] == 0.82
  # 5 cm higher: within twice the gap, the same (sloping) surface, unknown too
  cells[(6, 0)] = (0.80, [(0.80, 8, ALL, 0.01)])
  read, lv, nlv = floating_grid(cells, n=7)
  nlv[6, 6] = 0
  assert drop(read, lv, nlv) == 7 + 6 and np.all(np.isnan(read[6, :6, 0]))


def test_a_box_top_next_to_the_floor_is_kept():
  # a 0.4 m box in row 4: unreachable (a 0.4 m step), its edge row 3 has a face (a tall level) under the top
  cells = {(3, j): (0.4, [(0.2, 20, ALL, 0.39), (0.4, 8, ALL, 0.01)]) for j in range(5)}
  cells |= {(4, j): (0.4, [(0.4, 8, ALL, 0.01)]) for j in range(5)}
  read, lv, nlv = floating_grid(cells)
  assert drop(read, lv, nlv) == 0
  assert np.all(read[3:, :, 0] == 0.4)


def test_a_single_return_near_the_feet_does_not_start_a_ladder_up_a_table_leg():
  # the robot's cell holds a return of a leg 0.28 m up; (3, 2) a flat piece of the leg at 0.5 (4 returns, two
  # quadrants): from 0.28 a step of 0.22, from the floor one of 0.5. Row 4: the table over the floor.
  cells = {(2, 2): (0.0, [FLOOR, (0.28, 1, 0b0001, 0.0)]), (3, 2): (0.0, [FLOOR, (0.5, 4, 0b0011, 0.01)])}
  cells |= {(4, j): (0.75, [FLOOR, TOP]) for j in range(5)}
  read, lv, nlv = floating_grid(cells)
  assert drop(read, lv, nlv) == 5 and np.all(read[4, :, 0] == 0.0)
  # a seed must be a surface: the same leg piece as the robot cell's reading would seed it
  cells[(2, 2)] = (0.28, [FLOOR, (0.28, 1, 0b0001, 0.0)])
  read, lv, nlv = floating_grid(cells)
  assert drop(read, lv, nlv) == 0 and np.all(read[4, :, 0] == 0.75)


def test_a_fused_table_reads_the_floor_where_it_was_seen_beneath_and_is_invalid_where_not():
  from omnistair.perception.frames import FootFrame
  from omnistair.perception.rolling_map import RollingMap, RollingMapCfg

  # a table top at 0.75 m over x in [0.55, 0.7] (the grid's far rows, inside the terrain band there); the floor
  # seen everywhere else and under the top's near half, x < 0.6
  rng = np.random.default_rng(3)
  m = RollingMap(RollingMapCfg())
  for k in range(10):
    x, y = rng.uniform(-0.7, 0.7, 30000), rng.uniform(-0.5, 0.5, 30000)
    top = x >= 0.55
    floor = ~top | (x < 0.6)
    pts = np.concatenate([np.column_stack([x[top], y[top], np.full(top.sum(), 0.75)]),
                          np.column_stack([x[floor], y[floor], np.zeros(floor.sum())])])
    m.fuse(pts, np.array([0.0, 0.0, 1.2]), np.array([0.0, 0.0, 0.78]), 0.1 * (k + 1))
  local = m.extract(FootFrame(0.0, 0.0, 0.0, 0.0), 1.0)
  x = -0.7 + (np.arange(28) + 0.5) * 0.05  # cell centres along x
  assert np.all(local.height[x < 0.55] == 0.0) and not local.invalid[x < 0.55].any()
  assert np.all(local.height[(x > 0.55) & (x < 0.6)] == 0.0)  # rows 25 (0.575): the floor seen beneath
  assert local.invalid[x > 0.6].all()  # rows 26, 27: only the top seen, unknown
  assert np.all(local.info["confidence"][x > 0.6] == 0.0) and np.all(local.info["cell_offset"][x > 0.6] == 0.0)

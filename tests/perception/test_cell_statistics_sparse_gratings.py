"""The 'top' statistic on sparsely seen gratings: a level held by the four diagonal neighbours, hand-worked."""

from functools import partial

import pytest

import level_tables

from omnistair.perception import cell_statistics

ALL = 15  # points in all four quadrants of the cell
FLOOR = (-0.56, 0.125, 0.125, 6, ALL)  # the floor 0.56 m below a grated landing, seen through its gaps
BARS = (0.0, 0.13, 0.125, 2, 0b1010)  # bar tops seen twice at the cell's +x side: the landing the robot is on


levels = partial(level_tables.levels, n=5)
top_height = partial(level_tables.top_height, n=5)  # a 5 x 5 grid, centre (2, 2) at 0.125


DIAGONALS = [(1, 1), (1, 3), (3, 1), (3, 3)]
EDGES = [(1, 2), (3, 2), (2, 1), (2, 3)]


def sparse_landing():
  """Every cell of the 3 x 3 block sees the floor; the bars only in the centre cell and its diagonal neighbours
  (single returns): 5 of 8 neighbours hold both heights, short of the 7 in 8 that 'seen through' needs."""
  supported = {c: [FLOOR] for c in [(2, 2)] + DIAGONALS + EDGES}
  every = {c: [FLOOR] for c in EDGES} | {c: [FLOOR, BARS] for c in [(2, 2)] + DIAGONALS}
  return supported, every


def test_bars_held_by_the_four_diagonal_neighbours_are_read():
  supported, every = sparse_landing()
  # 'level' reads the floor (the supported points); the bars are 2 points in two quadrants: they do not span
  assert cell_statistics.nearest_level(levels(every)[0][2, 2], 2, 0.125, 0.125) == 0
  assert top_height(supported, every) == pytest.approx(0.0)
  # one diagonal neighbour without the bars: the floor is read
  every[(3, 3)] = [FLOOR]
  assert top_height(supported, every) == pytest.approx(-0.56)
  # whatever the edge neighbours hold (here the bars as well in three of them: still 7 in 8 missing)
  for c in EDGES[:3]:
    every[c] = [FLOOR, BARS]
  every[(3, 3)] = [FLOOR]
  assert top_height(supported, every) == pytest.approx(-0.56)


def test_a_diagonal_neighbour_holds_a_level_by_its_median_within_the_level_gap():
  supported, every = sparse_landing()
  every[(1, 3)] = [FLOOR, (0.029,) + BARS[1:]]  # 2.9 cm over the centre's bars: the same surface
  assert top_height(supported, every) == pytest.approx(0.0)
  every[(1, 3)] = [FLOOR, (0.031,) + BARS[1:]]
  assert top_height(supported, every) == pytest.approx(-0.56)


def test_a_level_at_most_two_level_gaps_over_the_reading_is_left_to_the_other_rules():
  # a tread at 0.15 with noise 4-6 cm above it in every cell (range noise at a nosing): not a surface over it
  tread = (0.15, 0.125, 0.125, 6, ALL)
  supported = {c: [tread] for c in [(2, 2)] + DIAGONALS}
  for rise, read in ((0.055, 0.15), (0.065, 0.215)):
    high = (0.15 + rise, 0.13, 0.125, 1, 0b0010)
    every = {c: [tread, high] for c in [(2, 2)] + DIAGONALS}
    assert top_height(supported, every) == pytest.approx(read)


def test_the_rule_needs_all_four_diagonal_neighbours_inside_the_grid():
  supported = {(a, b): [FLOOR] for a in range(2) for b in range(2)}
  every = {(a, b): [FLOOR, BARS] for a in range(2) for b in range(2)}
  every[(0, 1)] = every[(1, 0)] = [FLOOR]  # the corner's three neighbours: 1 of 3 holds both, no 'seen through'
  assert top_height(supported, every, 0, 0) == pytest.approx(-0.56)
  assert top_height(supported, every, 1, 1) == pytest.approx(-0.56)  # three of its diagonals hold nothing


def test_a_solid_nosing_is_never_read_by_the_diagonal_rule():
  # a riser along y at x = 0.14 (just past the centre, 0.125): the lower tread (0.0) under the centre, the
  # upper (0.2) in the cells i >= 3 and as a sliver in the centre column; riser-face returns in between
  lower, upper = (0.0, 0.12, 0.125, 10, ALL), (0.2, 0.145, 0.125, 3, 0b1010)
  cells = {(a, b): [(0.0, 0.025 + 0.05 * a, 0.125, 12, ALL)] for a in range(2) for b in range(5)}
  cells |= {(a, b): [(0.2, 0.175 + 0.05 * (a - 3), 0.125, 12, ALL)] for a in range(3, 5) for b in range(5)}
  cells |= {(2, b): [lower, (0.1, 0.14, 0.125, 3, 0b1010), upper] for b in range(5)}
  assert top_height(cells, cells) == pytest.approx(0.0)
  # with the upper tread's returns smeared into one near diagonal neighbour as well: three of four
  cells[(1, 1)] = [(0.0, 0.075, 0.075, 12, ALL), (0.2, 0.095, 0.075, 1, 0b0010)]
  assert top_height(cells, cells) == pytest.approx(0.0)

"""Rails (a floating surface seen beneath only beside it, rising along it) and box and wall tops next to the floor,
hand-worked on drop_floating."""

import numpy as np

from floating_cells import ALL, drop, floating_grid

FLOOR = (0.0, 8, ALL, 0.01)
RAIL = 0.9  # m, the rail's height at column 0
RISE = 0.04  # m a cell: a 0.5 m/m rail (2.5 cm a 5 cm cell) and range noise, more than the 3 cm level gap


def rail(j, count=2):
  """The rail's level in column j: a few returns in two quadrants, no height span."""
  return (RAIL + RISE * j, count, 0b0011, 0.0)


def test_a_rail_seen_only_from_above_is_unknown_from_the_floor_cell_that_saw_a_return_of_it():
  # 7 x 7 grid: row 5 the rail (only its returns: nothing seen beneath it), the floor on both sides; (4, 3) reads
  # the floor and holds one return of the rail above it. The rail rises 4 cm a cell: within twice the 3 cm gap.
  cells = {(5, j): (RAIL + RISE * j, [rail(j)]) for j in range(7)}
  cells[(4, 3)] = (0.0, [FLOOR, rail(3, count=1)])
  read, lv, nlv = floating_grid(cells, n=7)
  assert drop(read, lv, nlv) == 7
  assert np.all(np.isnan(read[5, :, 0]))  # unknown: the rasterization leaves them invalid
  assert read[4, 3, 0] == 0.0 and np.all(read[[3, 4, 6], :, 0] == 0.0)
  # no return of the rail in a floor cell: nothing says the floor goes on under it, the rail stays
  cells[(4, 3)] = (0.0, [FLOOR])
  read, lv, nlv = floating_grid(cells, n=7)
  assert drop(read, lv, nlv) == 0 and np.allclose(read[5, :, 0], RAIL + RISE * np.arange(7))


def test_a_rail_over_a_floor_seen_in_one_of_its_cells_reads_the_floor_there_and_is_unknown_along_it():
  # (5, 3) holds the floor under the rail; the rail cells beside it rise 4 cm a cell
  cells = {(5, j): (RAIL + RISE * j, [rail(j)]) for j in range(7)}
  cells[(5, 3)] = (RAIL + 3 * RISE, [FLOOR, rail(3)])
  read, lv, nlv = floating_grid(cells, n=7)
  assert drop(read, lv, nlv) == 7
  assert read[5, 3, 0] == 0.0
  assert np.all(np.isnan(read[5, [0, 1, 2, 4, 5, 6], 0]))
  # a rail that rises 7 cm a cell (more than twice the gap): the cells beside the dropped one are another surface
  cells = {(5, j): (RAIL + 0.07 * j, [(RAIL + 0.07 * j, 2, 0b0011, 0.0)]) for j in range(7)}
  cells[(5, 3)] = (RAIL + 0.21, [FLOOR, (RAIL + 0.21, 2, 0b0011, 0.0)])
  read, lv, nlv = floating_grid(cells, n=7)
  assert drop(read, lv, nlv) == 1 and read[5, 3, 0] == 0.0
  assert np.allclose(read[5, [0, 1, 2, 4, 5, 6], 0], RAIL + 0.07 * np.array([0, 1, 2, 4, 5, 6]))


def test_a_box_whose_face_returns_fall_in_the_floor_cell_keeps_its_top():
  # a 0.5 m box over rows 5 and 6, its face on the boundary between rows 4 and 5: row 4 (the floor) holds the
  # face's returns (a tall level) and one of the top; the box cells only the top
  face = (0.25, 20, ALL, 0.49)
  top = (0.5, 8, ALL, 0.01)
  for reading in (0.0, 0.5):  # row 4 read as the floor, or as the top (its return is the cell's highest)
    cells = {(4, j): (reading, [FLOOR, face, (0.5, 1, 0b0001, 0.0)]) for j in range(7)}
    cells |= {(i, j): (0.5, [top]) for i in (5, 6) for j in range(7)}
    read, lv, nlv = floating_grid(cells, n=7)
    assert drop(read, lv, nlv) == 0
    assert np.all(read[5:, :, 0] == 0.5) and np.all(read[4, :, 0] == reading)


def test_a_box_top_is_kept_next_to_a_floor_cell_that_saw_a_return_of_it():
  # the face in the box's own edge row 5 (a tall level under the top), row 6 the top only; the floor cells of row
  # 4 read the floor and hold two returns of the top (range noise): the face stops the unknown at the edge
  cells = {(4, j): (0.0, [FLOOR, (0.5, 2, 0b0001, 0.0)]) for j in range(7)}
  cells |= {(5, j): (0.5, [(0.25, 20, ALL, 0.49), (0.5, 8, ALL, 0.01)]) for j in range(7)}
  cells |= {(6, j): (0.5, [(0.5, 8, ALL, 0.01)]) for j in range(7)}
  read, lv, nlv = floating_grid(cells, n=7)
  assert drop(read, lv, nlv) == 0
  assert np.all(read[5:, :, 0] == 0.5)


def test_a_thin_wall_with_face_returns_keeps_its_top():
  # a 1 m wall one cell thick (row 5), its face seen: in its own cells (a stack of short levels all the way up),
  # or in the floor cells before it (row 4); the floor cells hold a return of its top
  stack = [(0.2 * k, 4, 0b0001, 0.02) for k in range(1, 5)]  # one quadrant each: no step
  top = (1.0, 6, ALL, 0.01)
  cells = {(4, j): (0.0, [FLOOR, (1.0, 1, 0b0001, 0.0)]) for j in range(7)}
  cells |= {(5, j): (1.0, [FLOOR] + stack + [top]) for j in range(7)}
  read, lv, nlv = floating_grid(cells, n=7)
  assert drop(read, lv, nlv) == 0 and np.all(read[5, :, 0] == 1.0)
  cells = {(4, j): (0.0, [FLOOR] + stack + [(1.0, 1, 0b0001, 0.0)]) for j in range(7)}
  cells |= {(5, j): (1.0, [top]) for j in range(7)}
  read, lv, nlv = floating_grid(cells, n=7)
  assert drop(read, lv, nlv) == 0 and np.all(read[5, :, 0] == 1.0)

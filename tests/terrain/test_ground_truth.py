"""Ground-truth maps sit on the project grid, in the foot frame."""

import math

import numpy as np

from omnistair.grid import GRID
from omnistair.perception.frames import FootFrame
from omnistair.terrain.ground_truth import ground_truth_map, ground_truth_with_masks
from omnistair.terrain.spec_file import parse_terrain

STEP = parse_terrain({"features": [{"type": "box", "center": [1.5, 0.0], "size": [2.0, 4.0], "height": 0.2}]})


def test_heights_at_cell_centres_relative_to_the_frame():
  gt = ground_truth_map(STEP, FootFrame(0.0, 0.0, 0.05, 0.0))
  assert gt.shape == GRID.shape and gt.dtype == np.float32
  xs = GRID.x_centers()
  np.testing.assert_allclose(gt[xs > 0.5], 0.15, atol=1e-7)
  np.testing.assert_allclose(gt[xs < 0.5], -0.05, atol=1e-7)


def test_yawed_frame_sees_the_step_on_its_right():
  gt, edge, flat = ground_truth_with_masks(STEP, FootFrame(0.0, 0.0, 0.0, math.pi / 2))
  ys = GRID.y_centers()
  # facing +y, world +x is the frame's -y: the box edge (world x = 0.5) is beyond the map (|y| <= 0.5)
  assert np.all(gt == 0.0) and not edge.any() and flat.all()
  gt2 = ground_truth_map(STEP, FootFrame(0.3, 0.0, 0.0, math.pi / 2))
  np.testing.assert_allclose(gt2[:, ys < -0.2], 0.2)
  np.testing.assert_allclose(gt2[:, ys > -0.2], 0.0)

"""Ground-truth local maps from a terrain spec on the project grid (robot excluded by construction).

The ground truth is the walkable surface (:func:`omnistair.terrain.heights.height_at`): structures a
sensor sees above it (ceilings, handrails, tables, door frames, the underside of a flight above) are
not in it, and open or grated treads count with their top surface.
"""

from __future__ import annotations

import numpy as np

from omnistair.grid import GRID, GridSpec
from omnistair.perception.frames import FootFrame
from omnistair.perception.metrics import edge_flat_masks
from omnistair.terrain.heights import height_at
from omnistair.terrain.spec import TerrainSpec


def ground_truth_map(spec: TerrainSpec, frame: FootFrame, grid: GridSpec = GRID) -> np.ndarray:
  """Terrain height at every cell centre of the foot frame, relative to the frame origin; float32 [NX, NY]."""
  world = frame.to_world_xy(grid.centers_xy())
  return (height_at(spec, world[..., 0], world[..., 1]) - frame.z).astype(np.float32)


def ground_truth_with_masks(spec: TerrainSpec, frame: FootFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """(height, M_edge, M_flat) of the ground-truth map (thresholds in omnistair.perception.metrics)."""
  gt = ground_truth_map(spec, frame)
  edge, flat = edge_flat_masks(gt)
  return gt, edge, flat

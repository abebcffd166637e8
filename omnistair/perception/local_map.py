"""The local map every producer returns (rolling map, probabilistic baseline, ground truth)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from omnistair.grid import GRID


@dataclass(frozen=True)
class CellArray:
  """One per-cell array a rolling map may give (``LocalMap.info[name]``) and a dataset may store."""
  shape: tuple[int, ...]
  """Its shape after [NX, NY]."""
  holds: str
  """What it holds, in words (the ONNX input metadata)."""
  network_input: bool = True
  """A network may take it as an input channel; otherwise it reads it only through a rule."""
  map_flag: str | None = None
  """The ``RollingMapCfg`` flag (off by default) that makes the rolling map give it; None: always given."""
  unmeasured: str = "invalid cells must hold 0"
  """What it holds where there is nothing to say."""
  y_half_axis: int | None = None
  """The axis (of ``shape``) that splits each cell into its right and left halves (swapped in a mirrored map)."""
  xy_vector: bool = False
  """Its last axis is an (x, y) vector in the map frame (y flips sign in a mirrored map)."""


CELL_ARRAYS = {
  "height_range": CellArray((), "height range of the returns the cell's statistic was taken over (m)"),
  "cell_offset": CellArray((2,), "xy centroid of the chosen returns relative to the cell centre (cells)",
                           xy_vector=True),
  "sub_cells": CellArray((2, 2, 2), "per 2 x 2 quadrant [x half, y half]: height minus the cell's (m), holds "
                         "points 0/1", map_flag="cell_quadrants", y_half_axis=1),
  "ray_ceiling": CellArray((2, 2), "per quadrant [x half, y half], the lowest height a ray passed over it at, in "
                           "the foot frame (m)", network_input=False, map_flag="ray_ceilings", y_half_axis=1,
                           unmeasured="cells no ray passed over must hold NO_CEILING (100 m)"),
}
"""Every per-cell array a rolling map may give; ``ray_ceiling`` (``kernels.NO_CEILING`` where no ray passed, also
in invalid cells) is read by a network only through its ceiling rule (``NetConfig.ceiling_margin``)."""

CELL_ARRAY_SHAPES = {n: a.shape for n, a in CELL_ARRAYS.items()}
CELL_INPUT_SHAPES = {n: a.shape for n, a in CELL_ARRAYS.items() if a.network_input}
"""The per-cell arrays a reconstruction network may take as input channels, with their shapes after [NX, NY]."""
MAP_FLAGS = {n: a.map_flag for n, a in CELL_ARRAYS.items() if a.map_flag}
"""The ``RollingMapCfg`` flag (off by default) that makes the rolling map give each of these arrays."""
KEPT_IN_INVALID_CELLS = {n: a.unmeasured for n, a in CELL_ARRAYS.items() if a.unmeasured != CellArray.unmeasured}
"""Per-cell arrays that hold a value in unmeasured cells too (rays pass over cells that hold no return)."""


def network_cell_inputs(cell_inputs, max_cell_offset: float | None = None,
                        ceiling_margin: float | None = None) -> tuple[str, ...]:
  """The ``LocalMap.info`` arrays a reconstruction network needs at every call: its ``cell_inputs``,
  ``cell_offset`` when it takes off-centre cells as unmeasured (``max_cell_offset``), and ``ray_ceiling``
  when it marks the cells that read above the rays (``ceiling_margin``)."""
  names = tuple(cell_inputs)
  rules = (("cell_offset", max_cell_offset), ("ray_ceiling", ceiling_margin))
  return names + tuple(n for n, v in rules if v is not None and n not in names)


def zero_cell_inputs(names, lead: tuple[int, ...] = ()) -> dict[str, np.ndarray]:
  """All-zero float32 cell inputs ``lead + [NX, NY] + CELL_ARRAY_SHAPES[name]`` for ``names`` (examples
  for export, latency benches and MAC counts)."""
  return {n: np.zeros(lead + GRID.shape + CELL_ARRAY_SHAPES[n], np.float32) for n in names}


@dataclass(frozen=True)
class LocalMap:
  """A robot-centric 28 x 20 map in the foot frame.

  ``height``: float32 [NX, NY], metres above the foot-frame origin; invalid cells hold 0.
  ``invalid``: bool [NX, NY], True where no reliable measurement exists.
  ``t``: time (s) of the pose the map was extracted for. ``info``: producer counters.
  """

  height: np.ndarray
  invalid: np.ndarray
  t: float = 0.0
  info: dict = field(default_factory=dict)

  def __post_init__(self):
    if self.height.shape != GRID.shape or self.invalid.shape != GRID.shape:
      raise ValueError(f"LocalMap arrays must be {GRID.shape}, got {self.height.shape} and {self.invalid.shape}")

  @property
  def valid(self) -> np.ndarray:
    return ~self.invalid

  @property
  def coverage(self) -> float:
    return float(self.valid.mean())

  @staticmethod
  def empty(t: float = 0.0, **info) -> "LocalMap":
    """An all-invalid map (no data, no pose)."""
    return LocalMap(np.zeros(GRID.shape, np.float32), np.ones(GRID.shape, bool), t, dict(info))

"""The local map every producer returns (rolling map, probabilistic baseline, ground truth)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from omnistair.grid import GRID

CELL_INPUT_SHAPES = {"height_range": (), "cell_offset": (2,), "sub_cells": (2, 2, 2)}
"""Per-cell arrays of a rolling-map ``LocalMap.info`` that a reconstruction network may take, with
their shapes after [NX, NY]: ``height_range`` (m), ``cell_offset`` (cells) and ``sub_cells`` (per
2 x 2 quadrant [x half, y half]: height minus the cell's (m), holds points 0/1); 0 in invalid cells."""
CELL_ARRAY_SHAPES = {**CELL_INPUT_SHAPES, "ray_ceiling": (2, 2)}
"""Every per-cell array a rolling map may give and a dataset may store: the network inputs and
``ray_ceiling`` (per quadrant, the lowest height a ray passed over it at, in the foot frame (m);
``kernels.NO_CEILING`` where none, also in invalid cells), which a network reads only through its
ceiling rule (``NetConfig.ceiling_margin``)."""

MAP_FLAGS = {"sub_cells": "cell_quadrants", "ray_ceiling": "ray_ceilings"}
"""The ``RollingMapCfg`` flag (off by default) that makes the rolling map give each of these arrays."""

KEPT_IN_INVALID_CELLS = {"ray_ceiling": "cells no ray passed over must hold NO_CEILING (100 m)"}
"""Per-cell arrays that hold a value in unmeasured cells too (rays pass over cells that hold no return),
with what they hold where there is nothing to say; the others hold 0 in invalid cells."""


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

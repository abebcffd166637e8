"""The local map every producer returns (rolling map, probabilistic baseline, ground truth)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from omnistair.grid import GRID


@dataclass(frozen=True)
class CellArray:
  """One per-cell array a rolling map gives (``LocalMap.info[name]``), a dataset stores and a network may take."""
  shape: tuple[int, ...]
  """Its shape after [NX, NY]."""
  holds: str
  """What it holds, in words (the ONNX input metadata)."""
  unmeasured: str = "invalid cells must hold 0"
  """What it holds where there is nothing to say."""
  xy_vector: bool = False
  """Its last axis is an (x, y) vector in the map frame (y flips sign in a mirrored map)."""


CELL_ARRAYS = {
  "cell_offset": CellArray((2,), "xy centroid of the chosen returns relative to the cell centre (cells)",
                           xy_vector=True),
}
"""Every per-cell array a rolling map gives besides height and mask."""

CELL_ARRAY_SHAPES = {n: a.shape for n, a in CELL_ARRAYS.items()}


def network_cell_inputs(max_cell_offset: float | None = None) -> tuple[str, ...]:
  """The ``LocalMap.info`` arrays a reconstruction network needs at every call: ``cell_offset`` when it
  takes off-centre cells as unmeasured or marks them (``max_cell_offset``), none otherwise."""
  return () if max_cell_offset is None else ("cell_offset",)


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
    """An all-invalid map (no data, no pose); its info holds every cell array, all zero as in invalid cells, so
    a network that takes them runs on it (the map before the first cloud)."""
    return LocalMap(np.zeros(GRID.shape, np.float32), np.ones(GRID.shape, bool), t,
                    {**zero_cell_inputs(CELL_ARRAYS), **info})

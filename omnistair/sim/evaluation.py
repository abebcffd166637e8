"""Pooled map-quality metrics over pipeline steps (shared by the demo and `eval mapping`)."""

from __future__ import annotations

import numpy as np

from omnistair.perception.metrics import map_metrics


CELL_SETS = {
  "rolling_map": "the raw rolling map's valid cells",
  "baseline": "the probabilistic baseline's valid cells",
  "egau": "all cells",
  "egau_on_raw_valid": "the raw rolling map's valid cells",
}
"""The cells each producer's metrics of :meth:`MapAccumulator.add_step` are computed on. A raw map has
no height on its invalid cells, so it is scored on its valid ones; EGAU fills every cell, and is
scored both on all of them and on the raw map's valid ones (the same cells as the raw map: compare
``egau_on_raw_valid`` with ``rolling_map``; ``egau`` includes the unmeasured cells, harder ones)."""


class MapAccumulator:
  """Collects ground truth and each producer's maps; `result()` pools all cells of all frames."""

  def __init__(self):
    self.gt: list[np.ndarray] = []
    self.maps: dict[str, tuple[list, list]] = {}

  def add(self, gt: np.ndarray, **maps) -> None:
    """Add one frame: ``maps`` are name -> (height [NX, NY], valid [NX, NY]) or None."""
    self.gt.append(gt)
    for name, hv in maps.items():
      if hv is None:
        continue
      h, v = self.maps.setdefault(name, ([], []))
      h.append(hv[0])
      v.append(hv[1])

  def add_step(self, step, recon: np.ndarray | None = None) -> None:
    """Add a :class:`omnistair.sim.pipeline.StepResult` (and an optional reconstruction), each map
    on the cells of :data:`CELL_SETS`."""
    b = step.baseline
    self.add(step.gt, rolling_map=(step.local.height, step.local.valid),
             baseline=None if b is None else (b.height, b.valid),
             egau=None if recon is None else (recon, np.ones(recon.shape, bool)),
             egau_on_raw_valid=None if recon is None else (recon, step.local.valid))

  def result(self) -> dict:
    out = {"frames": len(self.gt)}
    if not self.gt:
      return out
    gt = np.stack(self.gt)
    for name, (h, v) in self.maps.items():
      out[name] = map_metrics(np.stack(h), gt, np.stack(v))
    return out

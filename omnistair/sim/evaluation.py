"""Pooled map-quality metrics over pipeline steps (shared by the demo and `eval mapping`)."""

from __future__ import annotations

import numpy as np

from omnistair.perception.metrics import map_metrics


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
    """Add a :class:`omnistair.sim.pipeline.StepResult` (and an optional reconstruction)."""
    b = step.baseline
    self.add(step.gt, rolling_map=(step.local.height, step.local.valid),
             baseline=None if b is None else (b.height, b.valid),
             egau=None if recon is None else (recon, np.ones(recon.shape, bool)))

  def result(self) -> dict:
    out = {"frames": len(self.gt)}
    if not self.gt:
      return out
    gt = np.stack(self.gt)
    for name, (h, v) in self.maps.items():
      out[name] = map_metrics(np.stack(h), gt, np.stack(v))
    return out

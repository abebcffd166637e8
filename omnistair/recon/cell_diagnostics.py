"""Which per-cell input tells the edge cells a map reads on the wrong tread.

The raw map's measured lower-side edge cells that read more than :data:`WRONG` high (the lower tread
near the riser not seen, the cell's returns all from the upper tread) look like upper-side cells
read right to a network that sees one height per cell. :func:`cell_input_separation` scores how well
each cell input of a dataset separates the two groups (area under the ROC curve of a per-cell score;
0.5 is chance), and how often the quadrants of measured flat cells are empty (the input's noise).
"""

from __future__ import annotations

import numpy as np

from omnistair.perception.metrics import edge_classes, edge_flat_masks, sobel_xy
from omnistair.recon.dataset import FrameArrays

WRONG = 0.05
"""A raw edge cell at least this far above its ground truth reads on the wrong tread (m; as
``metrics.GROSS_EDGE_ERROR``)."""
QUADRANT_SIGN = np.array([-1.0, 1.0])
"""Direction of a cell's halves from its centre: index 0 rear / right, 1 front / left."""


def auc(pos: np.ndarray, neg: np.ndarray) -> float:
  """P(score of a positive > score of a negative) + 0.5 P(equal): the Mann-Whitney AUC, ties counted
  half (NaN when a group is empty)."""
  pos, neg = np.ravel(pos).astype(np.float64), np.sort(np.ravel(neg).astype(np.float64))
  if not len(pos) or not len(neg):
    return float("nan")
  below = np.searchsorted(neg, pos, side="left")
  equal = np.searchsorted(neg, pos, side="right") - below
  return float((below + 0.5 * equal).sum() / (len(pos) * len(neg)))


def _uphill(gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """Unit vector [N, NX, NY] x 2 of the ground truth's Sobel gradient (0 on flat ground)."""
  gx, gy = sobel_xy(gt)
  norm = np.hypot(gx, gy)
  safe = np.where(norm > 0, norm, 1.0)
  return gx / safe, gy / safe


def cell_scores(fr: FrameArrays) -> dict[str, np.ndarray]:
  """Per-cell scores [N, NX, NY] of the cell inputs ``fr`` holds, each higher where a cell should be
  lower than it reads: ``cell_offset``: the return centroid's offset uphill (cells); ``height_range``:
  the range (m); ``sub_cells``: the share of the cell's downhill quadrants without points;
  ``ray_ceiling``: the height above the lowest ray that passed over the cell (m, :func:`lowest_ray`)."""
  ux, uy = _uphill(fr.gt)
  out = {}
  if fr.cell_offset is not None:
    out["cell_offset"] = fr.cell_offset[..., 0] * ux + fr.cell_offset[..., 1] * uy
  if fr.height_range is not None:
    out["height_range"] = fr.height_range
  if fr.sub_cells is not None:
    # [N, NX, NY, 2, 2]: each quadrant's direction from the centre along the uphill vector
    dot = ux[..., None, None] * QUADRANT_SIGN[:, None] + uy[..., None, None] * QUADRANT_SIGN[None, :]
    down = dot < 0
    empty = fr.sub_cells[..., 1] < 0.5
    out["sub_cells"] = (down & empty).sum((-1, -2)) / np.maximum(down.sum((-1, -2)), 1)
  if fr.ray_ceiling is not None:
    out["ray_ceiling"] = fr.raw - lowest_ray(fr.ray_ceiling)
  return out


def lowest_ray(ray_ceiling: np.ndarray) -> np.ndarray:
  """[N, NX, NY]: the lowest of a cell's quadrant ray ceilings ``ray_ceiling`` [N, NX, NY, 2, 2] (m): a cell
  whose returns all come from an upper tread reads above it when a ray passed low over its unseen part."""
  return ray_ceiling.min((-1, -2))


def off_centre_mask(fr: FrameArrays, max_cell_offset: float, beside_holes: bool = True) -> np.ndarray:
  """[N, NX, NY]: the cells a network with ``max_cell_offset`` (and ``off_centre_beside_holes``) takes as
  unmeasured (:func:`omnistair.recon.models.off_centre_cells`)."""
  import torch

  from omnistair.recon.models import off_centre_cells

  return off_centre_cells(torch.from_numpy(fr.raw), torch.from_numpy(fr.invalid), torch.from_numpy(fr.cell_offset),
                          max_cell_offset, beside_holes).numpy()


def above_ceiling_mask(fr: FrameArrays, margin: float) -> np.ndarray:
  """[N, NX, NY]: the cells a network with ``ceiling_margin`` marks (:func:`omnistair.recon.models.above_lowest_ray`)."""
  import torch

  from omnistair.recon.models import above_lowest_ray

  return above_lowest_ray(torch.from_numpy(fr.raw), torch.from_numpy(fr.invalid), torch.from_numpy(fr.ray_ceiling),
                          margin).numpy()


def _shares(mask: np.ndarray, groups: dict[str, np.ndarray]) -> dict[str, float]:
  return {k: float(mask[m].mean()) if m.any() else float("nan") for k, m in groups.items()}


def cell_input_separation(fr: FrameArrays, max_cell_offset: float | None = None, beside_holes: bool = True,
                          ceiling_margin: float | None = None) -> dict:
  """{"wrong_lower": cells, "right_upper": cells, "auc": {input: AUC}, "flat_empty_quadrants": share of
  measured flat cells with 0..4 empty quadrants (when the data has ``sub_cells``), "off_centre": share of
  the wrong lower, right upper, measured flat and all measured cells that ``max_cell_offset`` (beside
  holes too or only beside steps: ``beside_holes``) takes as unmeasured (when given and the data has
  ``cell_offset``), "above_ceiling": the share of each that a network with ``ceiling_margin`` marks (when
  given and the data has ``ray_ceiling``), "either": the share that one rule or the other picks (with
  both)}."""
  cls = edge_classes(fr.gt, fr.invalid)
  lower = cls["ascending-lower-measured"] | cls["descending-lower-measured"]
  upper = cls["ascending-upper-measured"] | cls["descending-upper-measured"]
  err = fr.raw - fr.gt
  wrong, right = lower & (err > WRONG), upper & (np.abs(err) < WRONG)
  scores = cell_scores(fr)
  res = {"wrong_lower": int(wrong.sum()), "right_upper": int(right.sum()),
         "auc": {k: auc(s[wrong], s[right]) for k, s in scores.items()}}
  flat = edge_flat_masks(fr.gt)[1] & ~fr.invalid
  groups = {"wrong_lower": wrong, "right_upper": right, "flat": flat, "measured": ~fr.invalid}
  masks = {}
  if max_cell_offset is not None and fr.cell_offset is not None:
    masks["off_centre"] = off_centre_mask(fr, max_cell_offset, beside_holes)
  if ceiling_margin is not None and fr.ray_ceiling is not None:
    masks["above_ceiling"] = above_ceiling_mask(fr, ceiling_margin)
  if len(masks) == 2:
    masks["either"] = masks["off_centre"] | masks["above_ceiling"]
  res.update({k: _shares(m, groups) for k, m in masks.items()})
  if fr.sub_cells is not None:
    n_empty = (fr.sub_cells[..., 1] < 0.5).sum((-1, -2))[flat]
    res["flat_empty_quadrants"] = [float((n_empty == k).mean()) if len(n_empty) else float("nan") for k in range(5)]
  return res

"""Map-quality metrics of the paper's Table II, defined once for the whole project (numpy only).

All maps are [..., NX, NY] heights in metres on the :mod:`omnistair.grid` grid.

* ``sobel_magnitude(h)``: ||grad h||_2 from 3x3 Sobel kernels normalised by 8 * resolution, so a
  plane of slope s reads s (m/m); borders replicate the edge cell.
* ``M_edge``: Sobel magnitude of the ground truth > ``EDGE_THRESHOLD`` (0.5 m/m: every riser of
  0.05 m or more, never a curriculum slope, tan(0.4 rad) = 0.42).
* ``M_flat``: Sobel magnitude of the ground truth < ``FLAT_THRESHOLD`` (0.1 m/m).
* G-MSE: mean squared height error over the evaluated cells (m^2).
* E-MAE / F-MAE: mean absolute height error inside M_edge / M_flat (m).
* F-Rgh: mean Sobel magnitude of the *prediction* inside M_flat (m/m).
* coverage: fraction of valid cells.
* ``edge_error_breakdown``: E-MAE split by where an edge cell lies (ascending / descending seen
  from the robot, upper / lower side of the step) and whether the input measured it, with the mean
  signed error and the share of gross errors (> 5 cm: the cell put on the wrong side of its step).
* ``squared_error_breakdown``: G-MSE split by region (edge / flat / sloped) and input state; the
  parts sum to G-MSE.

For raw (unfilled) maps pass ``valid``: errors are computed on valid cells only, and F-Rgh only on
flat cells whose whole 3x3 neighbourhood is valid (an invalid neighbour would fake a gradient).
Metrics over a batch pool all cells of all frames (not a mean of per-frame means). An empty
region gives NaN.
"""

from __future__ import annotations

import numpy as np

from omnistair.grid import GRID, RESOLUTION

EDGE_THRESHOLD = 0.5
FLAT_THRESHOLD = 0.1


def _pad(h: np.ndarray) -> np.ndarray:
  pad = [(0, 0)] * (h.ndim - 2) + [(1, 1), (1, 1)]
  return np.pad(h, pad, mode="edge")


def sobel_xy(h: np.ndarray, resolution: float = RESOLUTION) -> tuple[np.ndarray, np.ndarray]:
  """Sobel derivatives (dh/dx, dh/dy) in m/m; x is the first grid axis. [..., NX, NY] each.

  The operator of :mod:`omnistair.recon.sobel` (which the losses and the stepping penalty use), here
  in numpy and float64: this layer runs without torch."""
  p = _pad(np.asarray(h, dtype=np.float64))
  a, b, c = p[..., :-2, :-2], p[..., :-2, 1:-1], p[..., :-2, 2:]
  d, f = p[..., 1:-1, :-2], p[..., 1:-1, 2:]
  g, k, m = p[..., 2:, :-2], p[..., 2:, 1:-1], p[..., 2:, 2:]
  gx = ((g + 2 * k + m) - (a + 2 * b + c)) / (8 * resolution)
  gy = ((c + 2 * f + m) - (a + 2 * d + g)) / (8 * resolution)
  return gx, gy


def sobel_magnitude(h: np.ndarray, resolution: float = RESOLUTION) -> np.ndarray:
  """||grad h||_2 from Sobel kernels (m/m), same shape as h."""
  gx, gy = sobel_xy(h, resolution)
  return np.hypot(gx, gy)


def edge_flat_masks(gt: np.ndarray, edge_threshold: float = EDGE_THRESHOLD,
                    flat_threshold: float = FLAT_THRESHOLD) -> tuple[np.ndarray, np.ndarray]:
  """(M_edge, M_flat) boolean masks of a ground-truth map. The squared magnitude is compared with the
  squared thresholds (a multiply and an add are correctly rounded, a library's hypot need not be), so
  the masks are the same on every CPU, as :func:`omnistair.recon.sobel.exceeds`."""
  gx, gy = sobel_xy(gt)
  g2 = gx * gx + gy * gy
  return g2 > edge_threshold * edge_threshold, g2 < flat_threshold * flat_threshold


def _neighbourhood3(x: np.ndarray) -> list[np.ndarray]:
  """The 9 maps of each cell's 3x3 neighbourhood (itself included; borders replicate)."""
  p = _pad(x)
  nx, ny = x.shape[-2], x.shape[-1]
  return [p[..., i:i + nx, j:j + ny] for i in range(3) for j in range(3)]


def neighbourhood_valid(valid: np.ndarray) -> np.ndarray:
  """True where a cell and its 8 neighbours are all valid (borders replicate)."""
  return np.logical_and.reduce(_neighbourhood3(np.asarray(valid, dtype=bool)))


METRIC_PARTS = {"g_mse": ("sq_err", "cells"), "e_mae": ("edge_abs_err", "edge_cells"),
                "f_mae": ("flat_abs_err", "flat_cells"), "f_rgh": ("flat_grad", "rgh_cells")}
"""Each metric as a ratio of two per-map sums of :func:`metric_sums`: metric = sum(numerator) / sum(denominator)."""


def _checked(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  pred = np.asarray(pred, dtype=np.float64)
  gt = np.asarray(gt, dtype=np.float64)
  if pred.shape != gt.shape:
    raise ValueError(f"pred shape {pred.shape} != gt shape {gt.shape}")
  valid = np.ones(gt.shape, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
  if valid.shape != gt.shape:
    raise ValueError(f"valid shape {valid.shape} != gt shape {gt.shape}")
  return pred, gt, valid


def metric_sums(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray | None = None) -> dict[str, np.ndarray]:
  """Per-map sums and cell counts [...] of maps [..., NX, NY] whose ratios (:data:`METRIC_PARTS`) are
  the metrics: pooling maps (or groups of maps, as a terrain bootstrap does) adds these up."""
  pred, gt, valid = _checked(pred, gt, valid)
  edge, flat = edge_flat_masks(gt)
  err = pred - gt
  rgh_mask = flat & neighbourhood_valid(valid)
  rgh = sobel_magnitude(np.where(valid, pred, 0.0))

  def total(x: np.ndarray, mask: np.ndarray) -> np.ndarray:
    return np.where(mask, x, 0.0).sum(axis=(-2, -1))

  def count(mask: np.ndarray) -> np.ndarray:
    return mask.sum(axis=(-2, -1)).astype(np.float64)

  return {"sq_err": total(err ** 2, valid), "cells": count(valid),
          "edge_abs_err": total(np.abs(err), valid & edge), "edge_cells": count(valid & edge),
          "flat_abs_err": total(np.abs(err), valid & flat), "flat_cells": count(valid & flat),
          "flat_grad": total(rgh, rgh_mask), "rgh_cells": count(rgh_mask)}


def metrics_from_sums(sums: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
  """The four metrics (SI units) from sums of :func:`metric_sums` (already pooled to any shape); NaN
  where a region is empty."""
  out = {}
  for k, (num, den) in METRIC_PARTS.items():
    d = np.asarray(sums[den], dtype=np.float64)
    out[k] = np.where(d > 0, np.asarray(sums[num]) / np.where(d > 0, d, 1.0), np.nan)
  return out


def map_metrics(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray | None = None) -> dict[str, float]:
  """coverage, G-MSE, E-MAE, F-MAE, F-Rgh (SI units) of predictions against ground truth."""
  pred, gt, valid = _checked(pred, gt, valid)
  pooled = {k: v.sum() for k, v in metric_sums(pred, gt, valid).items()}
  return {"coverage": float(valid.mean()), **{k: float(v) for k, v in metrics_from_sums(pooled).items()}}


def _gt_and_mask(gt: np.ndarray, invalid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """(float64 ground truth, bool invalid mask) of the same shape, or a ValueError naming both shapes."""
  gt = np.asarray(gt, dtype=np.float64)
  invalid = np.asarray(invalid, dtype=bool)
  if invalid.shape != gt.shape:
    raise ValueError(f"invalid shape {invalid.shape} != gt shape {gt.shape}")
  return gt, invalid


EDGE_CLASSES = tuple(f"{d}-{s}-{m}" for d in ("ascending", "descending") for s in ("upper", "lower")
                     for m in ("measured", "unmeasured"))
"""Classes of :func:`edge_classes`: direction seen from the robot, side of the step, input state."""


def edge_classes(gt: np.ndarray, invalid: np.ndarray) -> dict[str, np.ndarray]:
  """{class: mask} splitting the M_edge cells of ground-truth maps [..., NX, NY] three ways.

  * ascending / descending: the ground truth rises / falls going away from the robot (the sign of
    grad h . the cell centre's offset from the grid origin, which is under the robot);
  * upper / lower: the cell's height is at or above / below the mean of its 3x3 neighbourhood;
  * measured / unmeasured: the input cell is valid / invalid.
  The eight masks partition M_edge.
  """
  gt, invalid = _gt_and_mask(gt, invalid)
  gx, gy = sobel_xy(gt)
  c = GRID.centers_xy()
  ascending = gx * c[..., 0] + gy * c[..., 1] > 0
  upper = gt >= sum(_neighbourhood3(gt)) / 9.0
  edge = edge_flat_masks(gt)[0]
  out = {}
  for d, dm in (("ascending", ascending), ("descending", ~ascending)):
    for s, sm in (("upper", upper), ("lower", ~upper)):
      for m, mm in (("measured", ~invalid), ("unmeasured", invalid)):
        out[f"{d}-{s}-{m}"] = edge & dm & sm & mm
  return out


def _class_breakdown(err: np.ndarray, classes: dict[str, np.ndarray], key: str) -> dict[str, dict[str, float]]:
  """{class: {"cells": share of the classes' cells, key: mean of err, "error_share": share of the
  summed err}} for disjoint masks, pooled over all frames (NaN mean for an empty class)."""
  count = {k: int(m.sum()) for k, m in classes.items()}
  summed = {k: float(err[m].sum()) for k, m in classes.items()}
  n, total = sum(count.values()), sum(summed.values())
  nan = float("nan")
  return {k: {"cells": count[k] / n if n else nan, key: summed[k] / count[k] if count[k] else nan,
              "error_share": summed[k] / total if total > 0 else nan}
          for k in classes}


def _error(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
  return np.asarray(pred, dtype=np.float64) - np.asarray(gt, dtype=np.float64)


GROSS_EDGE_ERROR = 0.05
"""|error| (m) above which :func:`edge_error_breakdown` counts an edge cell as gross: a third to a half
of the 0.10-0.20 m risers, i.e. the cell was put on the other side of its step or half-way up it."""


def edge_error_breakdown(pred: np.ndarray, gt: np.ndarray, invalid: np.ndarray) -> dict[str, dict[str, float]]:
  """{class: {"cells": fraction of M_edge, "e_mae": MAE (m), "error_share": fraction of the summed
  |error| over M_edge, "signed": mean error (m, positive above the truth), "gross": fraction of the
  class's cells with |error| > GROSS_EDGE_ERROR}} per :data:`EDGE_CLASSES`, pooled over all frames
  (NaN for an empty class)."""
  err = _error(pred, gt)
  classes = edge_classes(gt, invalid)
  out = _class_breakdown(np.abs(err), classes, "e_mae")
  signed = _class_breakdown(err, classes, "signed")
  gross = _class_breakdown((np.abs(err) > GROSS_EDGE_ERROR).astype(np.float64), classes, "gross")
  for k in out:
    out[k]["signed"], out[k]["gross"] = signed[k]["signed"], gross[k]["gross"]
  return out


REGION_CLASSES = tuple(f"{r}-{m}" for r in ("edge", "flat", "sloped") for m in ("measured", "unmeasured"))
"""Classes of :func:`region_classes`: ground-truth region, input state."""


def region_classes(gt: np.ndarray, invalid: np.ndarray) -> dict[str, np.ndarray]:
  """{class: mask} splitting every cell of ground-truth maps [..., NX, NY] by region (M_edge, M_flat,
  or ``sloped``: neither) and by input state (measured: valid input cell). The six masks partition
  the cells."""
  gt, invalid = _gt_and_mask(gt, invalid)
  edge, flat = edge_flat_masks(gt)
  regions = {"edge": edge, "flat": flat, "sloped": ~edge & ~flat}
  return {f"{r}-{m}": rm & mm for r, rm in regions.items() for m, mm in (("measured", ~invalid),
                                                                          ("unmeasured", invalid))}


def squared_error_breakdown(pred: np.ndarray, gt: np.ndarray, invalid: np.ndarray) -> dict[str, dict[str, float]]:
  """{class: {"cells": fraction of all cells, "mse": MSE (m^2), "error_share": fraction of the summed
  squared error}} per :data:`REGION_CLASSES`; ``cells * mse`` summed over the classes is G-MSE."""
  return _class_breakdown(_error(pred, gt) ** 2, region_classes(gt, invalid), "mse")


TABLE2_SCALE = {"g_mse": 1e-4, "e_mae": 1e-2, "f_mae": 1e-3, "f_rgh": 1e-2}
"""Units of Table II: G-MSE x1e-4 m^2, E-MAE x1e-2 m, F-MAE x1e-3 m, F-Rgh x1e-2."""
TABLE2_TITLES = {"g_mse": "G-MSE (x1e-4)", "e_mae": "E-MAE (x1e-2)", "f_mae": "F-MAE (x1e-3)", "f_rgh": "F-Rgh (x1e-2)"}
"""Column titles of Table II's metrics in its units."""


def in_table2_units(m: dict[str, float]) -> dict[str, float]:
  """Metrics divided by the Table II scale factors (other keys pass through)."""
  return {k: (v / TABLE2_SCALE[k] if k in TABLE2_SCALE else v) for k, v in m.items()}

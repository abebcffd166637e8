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

For raw (unfilled) maps pass ``valid``: errors are computed on valid cells only, and F-Rgh only on
flat cells whose whole 3x3 neighbourhood is valid (an invalid neighbour would fake a gradient).
Metrics over a batch pool all cells of all frames (not a mean of per-frame means). An empty
region gives NaN.
"""

from __future__ import annotations

import numpy as np

from omnistair.grid import RESOLUTION

EDGE_THRESHOLD = 0.5
FLAT_THRESHOLD = 0.1


def _pad(h: np.ndarray) -> np.ndarray:
  pad = [(0, 0)] * (h.ndim - 2) + [(1, 1), (1, 1)]
  return np.pad(h, pad, mode="edge")


def sobel_xy(h: np.ndarray, resolution: float = RESOLUTION) -> tuple[np.ndarray, np.ndarray]:
  """Sobel derivatives (dh/dx, dh/dy) in m/m; x is the first grid axis. [..., NX, NY] each."""
  p = _pad(np.asarray(h, dtype=np.float64))
  a = p[..., :-2, :-2]; b = p[..., :-2, 1:-1]; c = p[..., :-2, 2:]
  d = p[..., 1:-1, :-2]; f = p[..., 1:-1, 2:]
  g = p[..., 2:, :-2]; k = p[..., 2:, 1:-1]; m = p[..., 2:, 2:]
  gx = ((g + 2 * k + m) - (a + 2 * b + c)) / (8 * resolution)
  gy = ((c + 2 * f + m) - (a + 2 * d + g)) / (8 * resolution)
  return gx, gy


def sobel_magnitude(h: np.ndarray, resolution: float = RESOLUTION) -> np.ndarray:
  """||grad h||_2 from Sobel kernels (m/m), same shape as h."""
  gx, gy = sobel_xy(h, resolution)
  return np.hypot(gx, gy)


def edge_flat_masks(gt: np.ndarray, edge_threshold: float = EDGE_THRESHOLD,
                    flat_threshold: float = FLAT_THRESHOLD) -> tuple[np.ndarray, np.ndarray]:
  """(M_edge, M_flat) boolean masks of a ground-truth map."""
  g = sobel_magnitude(gt)
  return g > edge_threshold, g < flat_threshold


def neighbourhood_valid(valid: np.ndarray) -> np.ndarray:
  """True where a cell and its 8 neighbours are all valid (borders replicate)."""
  p = _pad(valid.astype(bool))
  out = np.ones(valid.shape, dtype=bool)
  nx, ny = valid.shape[-2], valid.shape[-1]
  for di in range(3):
    for dj in range(3):
      out &= p[..., di:di + nx, dj:dj + ny]
  return out


def _mean(x: np.ndarray, mask: np.ndarray) -> float:
  n = int(mask.sum())
  return float(x[mask].sum() / n) if n else float("nan")


def map_metrics(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray | None = None) -> dict[str, float]:
  """coverage, G-MSE, E-MAE, F-MAE, F-Rgh (SI units) of predictions against ground truth."""
  pred = np.asarray(pred, dtype=np.float64)
  gt = np.asarray(gt, dtype=np.float64)
  if pred.shape != gt.shape:
    raise ValueError(f"pred shape {pred.shape} != gt shape {gt.shape}")
  valid = np.ones(gt.shape, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
  if valid.shape != gt.shape:
    raise ValueError(f"valid shape {valid.shape} != gt shape {gt.shape}")
  edge, flat = edge_flat_masks(gt)
  err = pred - gt
  rgh = sobel_magnitude(np.where(valid, pred, 0.0))
  return {
    "coverage": float(valid.mean()),
    "g_mse": _mean(err ** 2, valid),
    "e_mae": _mean(np.abs(err), valid & edge),
    "f_mae": _mean(np.abs(err), valid & flat),
    "f_rgh": _mean(rgh, flat & neighbourhood_valid(valid)),
  }


TABLE2_SCALE = {"g_mse": 1e-4, "e_mae": 1e-2, "f_mae": 1e-3, "f_rgh": 1e-2}
"""Units of Table II: G-MSE x1e-4 m^2, E-MAE x1e-2 m, F-MAE x1e-3 m, F-Rgh x1e-2."""


def in_table2_units(m: dict[str, float]) -> dict[str, float]:
  """Metrics divided by the Table II scale factors (other keys pass through)."""
  return {k: (v / TABLE2_SCALE[k] if k in TABLE2_SCALE else v) for k, v in m.items()}

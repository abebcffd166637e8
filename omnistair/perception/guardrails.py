"""Guardrails around the reconstruction network: reject outlier cells before it, bound its output
after it, and fall back to the raw map when too little was measured for it to complete.

Three rules, each counted (:func:`guarded_reconstruction` returns the counts per map):

1. **Outlier cells** (:func:`outlier_cells`), before the network. A measured cell is rejected when
   its height is further from the median of its measured 8-neighbours than a stair riser can explain
   (``max_step``) *and* fewer than ``min_agree`` measured cells within 2 cells share its height (within
   ``agree_tol``): a real edge (a riser between two treads, a box top's corner) always has cells of
   its own height near it, a lone bad return has none. A cell with fewer than ``min_neighbours``
   measured neighbours is also judged against the support height 0 of the foot frame: it is
   rejected when ``|h|`` exceeds ``support_margin + support_grade * r`` (``r`` its horizontal
   distance from the frame's origin), the highest a stair the robot climbs can rise there.
   Rejected cells become unmeasured (height 0, masked, their cell inputs 0).
2. **Bound at measured cells** (:func:`bound_output`), after the network: the output may leave a
   measured cell's height by at most ``measured_bound``, or ``off_centre_bound`` (a riser) where the
   cell's returns lie off its centre (``cell_offset``), the cells the network is meant to correct.
   At a measured cell on an edge of the output (Sobel slope above ``edge_slope``, :func:`edge_bounds`)
   the bound is one-sided: the output may not rise above the cell's reading by more than ``edge_rise``
   (the ``top`` statistic reads the highest surface in the cell, so its centre is not higher), and may
   fall below it by more than ``edge_drop`` only where the cell's returns lie uphill of its centre
   (then by up to ``off_centre_bound``: the centre may be on the lower tread; returns off the centre
   across the slope, a grating's bars, are no such sliver). Optionally
   (``unmeasured_margin``, off by default) the output at unmeasured cells is kept within the measured
   heights' range plus a margin.
3. **Coverage fallback**: when under ``min_coverage`` of the cells are measured (after rule 1), the
   network does not run; the result is the raw map (0 in unmeasured cells) with its mask, and the
   map's report says ``fallback``.

Everything is vectorized over a leading batch axis: maps are [..., NX, NY]. numpy only, for the
onboard runtime (50 Hz, beside a ~4 ms network); a small part of the network's time per map.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from omnistair.grid import GRID
from omnistair.perception.metrics import EDGE_THRESHOLD, sobel_xy


@dataclass(frozen=True)
class GuardrailCfg:
  """Settings of the three guardrails (defaults measured in docs/guardrails.md)."""

  enabled: bool = True
  """Apply the guardrails at all (False: the bare network, as :meth:`ReconRunner.run`)."""
  max_step: float = 0.30
  """m; a measured cell further than this from its measured neighbours' median may be an outlier. Above
  the highest riser the terrains hold (0.23 m, ``terrain.curriculum.RISER_RANGE``) plus range noise."""
  agree_tol: float = 0.05
  """m; a neighbour within this of a cell's height agrees with it."""
  min_agree: int = 2
  """A cell with this many measured cells within 2 cells of it that share its height is never an outlier
  (the corner cell of a box top has 8, the end of a one-cell strip at the grid's border 2; a lone bad
  return 0, a pair of them 1)."""
  min_neighbours: int = 3
  """A cell with fewer measured neighbours than this is also checked against the support height."""
  support_margin: float = 0.35
  """m; the support check's allowance at the foot-frame origin: about one riser plus margin, for a
  robot straddling an edge."""
  support_grade: float = 1.0
  """m/m; the support check's allowance grows by this per metre from the origin (a 0.23 m riser on a
  0.25 m tread is a grade of 0.92)."""
  measured_bound: float | None = 0.05
  """m; the output may leave a measured cell whose returns lie at its centre by at most this (None:
  unbounded): the sensor's range noise (1.5-2 cm) plus margin, the tightest bound that regresses no
  Table II metric by more than 2 % with either cell statistic ('top', 'level') in docs/guardrails.md."""
  off_centre_bound: float | None = 0.25
  """m; the same for a measured cell whose returns' centroid lies more than ``centre_offset`` from its
  centre (``cell_offset``), whose height may come from a sliver of the next tread and which the network
  is meant to correct by up to a riser (None: unbounded). Every measured cell is bounded by this when
  the map gives no ``cell_offset``."""
  centre_offset: float = 0.25
  """cells; the off-centre limit (the shipped ``egau.onnx``'s ``max_cell_offset``)."""
  edge_slope: float | None = EDGE_THRESHOLD
  """m/m; a measured cell where the output's Sobel slope exceeds this is on an edge and gets the one-sided
  edge bound (None: no edge bound). Table II's edge threshold (0.5: every riser of 0.05 m or more)."""
  edge_rise: float = 0.0
  """m; at an edge cell the output may rise at most this above the cell's reading (the ``top`` statistic
  reads the highest surface in the cell; docs/guardrails.md)."""
  edge_drop: float = 0.0
  """m; at an edge cell whose returns lie at its centre or downhill of it, the output may fall at most this
  below the cell's reading; where they lie uphill of it, by up to ``off_centre_bound``."""
  unmeasured_margin: float | None = None
  """m; when set, the output at unmeasured cells is kept within [lowest - margin, highest + margin] of
  the map's measured heights (default None, unbounded: even one riser's margin cuts off the treads the
  network rightly extrapolates from a cold-start map of a flight; docs/guardrails.md)."""
  min_coverage: float = 0.01
  """Below this fraction of measured cells (under 6 of 560) the network does not run and the raw map is
  returned: below it the network scores no better than the raw map with 0 in its holes, above it far
  better (docs/guardrails.md)."""

  def __post_init__(self):
    for name in ("max_step", "agree_tol", "support_margin", "support_grade", "centre_offset", "edge_rise",
                 "edge_drop"):
      if not getattr(self, name) >= 0:
        raise ValueError(f"GuardrailCfg.{name} must be >= 0, got {getattr(self, name)}")
    for name in ("measured_bound", "off_centre_bound", "unmeasured_margin", "edge_slope"):
      v = getattr(self, name)
      if v is not None and not v >= 0:
        raise ValueError(f"GuardrailCfg.{name} must be >= 0 or None, got {v}")
    if not 0 <= self.min_coverage <= 1:
      raise ValueError(f"GuardrailCfg.min_coverage must be in [0, 1], got {self.min_coverage}")
    if not 0 <= self.min_agree <= 24 or not 0 <= self.min_neighbours <= 9:
      raise ValueError(f"GuardrailCfg.min_agree must be in [0, 24] and min_neighbours in [0, 9], got "
                       f"{self.min_agree}, {self.min_neighbours}")


REPORT_KEYS = ("enabled", "outliers", "clamped", "clamped_unmeasured", "measured", "fallback")
"""The keys of one map's report (``LocalMap.info["guardrails"]``): ints, the last a bool."""


def _radius() -> np.ndarray:
  """Horizontal distance (m) of every cell centre from the foot-frame origin. [NX, NY]"""
  return np.linalg.norm(GRID.centers_xy(), axis=-1)


_RADIUS = _radius()


def _shifted(h: np.ndarray, reach: int) -> np.ndarray:
  """The heights of every cell's neighbours within ``reach`` cells (Chebyshev, the cell itself left out;
  NaN off the grid and where ``h`` is NaN). [..., NX, NY, (2 reach + 1)^2 - 1]"""
  pad = np.pad(h, [(0, 0)] * (h.ndim - 2) + [(reach, reach)] * 2, constant_values=np.nan)
  nx, ny = h.shape[-2:]
  r = range(-reach, reach + 1)
  return np.stack([pad[..., reach + di:reach + di + nx, reach + dj:reach + dj + ny] for di in r for dj in r
                   if di or dj], axis=-1)


def neighbour_stats(height: np.ndarray, invalid: np.ndarray, agree_tol: float) -> tuple[np.ndarray, ...]:
  """(median of the measured 8-neighbours' heights (NaN with none), how many of them are measured, how
  many measured cells within 2 cells lie within ``agree_tol`` of the cell's own height) of every cell.
  Each [..., NX, NY]."""
  h = np.where(invalid, np.nan, height.astype(np.float32, copy=False))
  far = _shifted(h, 2)  # [..., NX, NY, 24]
  nb = far[..., _NEAR]  # [..., NX, NY, 8]
  count = np.isfinite(nb).sum(axis=-1)
  srt = np.sort(nb, axis=-1)  # NaN last
  lo = np.take_along_axis(srt, (np.maximum(count - 1, 0) // 2)[..., None], axis=-1)[..., 0]
  hi = np.take_along_axis(srt, np.minimum(count // 2, 7)[..., None], axis=-1)[..., 0]
  median = np.where(count > 0, 0.5 * (lo + hi), np.nan)
  with np.errstate(invalid="ignore"):
    agree = (np.abs(far - h[..., None]) <= agree_tol).sum(axis=-1)
  return median, count, agree


_NEAR = np.array([k for k, (di, dj) in enumerate((a, b) for a in range(-2, 3) for b in range(-2, 3) if a or b)
                  if abs(di) <= 1 and abs(dj) <= 1])
"""Which of the 24 neighbours within 2 cells are the 8 within 1."""


def outlier_cells(height: np.ndarray, invalid: np.ndarray, cfg: GuardrailCfg = GuardrailCfg()) -> np.ndarray:
  """Measured cells inconsistent with their measured neighbours or, with few neighbours, with the
  support height (rule 1 of the module docstring). bool [..., NX, NY]"""
  median, count, agree = neighbour_stats(height, invalid, cfg.agree_tol)
  valid = ~invalid
  with np.errstate(invalid="ignore"):
    off_neighbours = (count > 0) & (np.abs(height - median) > cfg.max_step) & (agree < cfg.min_agree)
  off_support = (count < cfg.min_neighbours) & (np.abs(height) > cfg.support_margin + cfg.support_grade * _RADIUS)
  return valid & (off_neighbours | off_support)


def measured_bounds(invalid: np.ndarray, cell_offset: np.ndarray | None,
                    cfg: GuardrailCfg = GuardrailCfg()) -> np.ndarray:
  """How far (m) the output may leave each measured cell: ``measured_bound`` at cells whose returns lie at
  their centre, ``off_centre_bound`` at the others and everywhere without ``cell_offset`` [..., NX, NY, 2]
  (inf: unbounded; at unmeasured cells too). float32 [..., NX, NY]"""
  inf = np.float32(np.inf)
  tight = inf if cfg.measured_bound is None else np.float32(cfg.measured_bound)
  loose = inf if cfg.off_centre_bound is None else np.float32(cfg.off_centre_bound)
  if cell_offset is None:
    b = np.full(invalid.shape, loose, np.float32)
  else:
    off = (cell_offset * cell_offset).sum(axis=-1) > cfg.centre_offset ** 2
    b = np.where(off, loose, tight).astype(np.float32)
  return np.where(invalid, inf, b)


def edge_bounds(out: np.ndarray, invalid: np.ndarray, cell_offset: np.ndarray | None,
                cfg: GuardrailCfg = GuardrailCfg()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """(edge cells, how far (m) the output may fall there, how far it may rise) of rule 2's edge bound: measured
  cells where the Sobel slope of the network's output ``out`` exceeds ``edge_slope``. The output may rise by
  ``edge_rise``; it may fall by ``off_centre_bound`` where the cell's returns lie uphill of its centre
  (``cell_offset`` . grad out > 0), and everywhere without ``cell_offset``; elsewhere by
  ``edge_drop``. bool, float32, float32 [..., NX, NY]"""
  gx, gy = sobel_xy(out)
  edge = ~invalid & (gx * gx + gy * gy > cfg.edge_slope ** 2)
  loose = np.float32(np.inf if cfg.off_centre_bound is None else cfg.off_centre_bound)
  if cell_offset is None:
    drop = np.full(invalid.shape, loose, np.float32)
  else:
    uphill = cell_offset[..., 0] * gx + cell_offset[..., 1] * gy > 0
    drop = np.where(uphill, loose, np.float32(cfg.edge_drop)).astype(np.float32)
  return edge, drop, np.full(invalid.shape, cfg.edge_rise, np.float32)


def bound_output(out: np.ndarray, height: np.ndarray, invalid: np.ndarray, cell_offset: np.ndarray | None = None,
                 cfg: GuardrailCfg = GuardrailCfg()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """(bounded output, measured cells it moved, unmeasured cells it moved) of the network's ``out``
  given its input map ``height`` / ``invalid`` and the cells' return offsets (rule 2). Each [..., NX, NY]."""
  b = measured_bounds(invalid, cell_offset, cfg)
  lo, hi = height - b, height + b  # unmeasured cells: b = inf
  if cfg.edge_slope is not None:
    edge, drop, rise = edge_bounds(out, invalid, cell_offset, cfg)
    lo, hi = np.where(edge, height - drop, lo), np.where(edge, height + rise, hi)
  res = np.clip(out, lo, hi)
  if cfg.unmeasured_margin is not None:
    m = np.float32(cfg.unmeasured_margin)
    lo = np.where(invalid, np.inf, height).min(axis=(-2, -1), keepdims=True) - m
    hi = np.where(invalid, -np.inf, height).max(axis=(-2, -1), keepdims=True) + m
    some = lo <= hi  # a map with no measured cell has no range to keep to
    res = np.where(invalid & some, np.clip(res, np.where(some, lo, 0), np.where(some, hi, 0)), res)
  moved = res != out
  return res.astype(np.float32, copy=False), moved & ~invalid, moved & invalid


Network = Callable[[np.ndarray, np.ndarray, dict], tuple[np.ndarray, np.ndarray]]
"""``net(height, invalid, cell_inputs) -> (height, edge probability)`` on a batch [B, NX, NY]."""


@dataclass(frozen=True)
class Guarded:
  """The result of :func:`guarded_reconstruction` on a batch of B maps."""

  height: np.ndarray  # float32 [B, NX, NY]: the bounded output, or the raw map (0 in holes) where fallback
  edge_prob: np.ndarray  # float32 [B, NX, NY]: the network's; 0 where fallback (the network did not run)
  invalid: np.ndarray  # bool [B, NX, NY]: all False, or the raw mask (outliers added) where fallback
  outliers: np.ndarray  # int [B]
  clamped: np.ndarray  # int [B]
  clamped_unmeasured: np.ndarray  # int [B]
  measured: np.ndarray  # int [B], measured cells after outlier rejection
  fallback: np.ndarray  # bool [B]

  def report(self, b: int = 0, enabled: bool = True) -> dict:
    """Map ``b``'s counts as a flat dict of ints and a bool (:data:`REPORT_KEYS`)."""
    return {"enabled": bool(enabled), "outliers": int(self.outliers[b]), "clamped": int(self.clamped[b]),
            "clamped_unmeasured": int(self.clamped_unmeasured[b]), "measured": int(self.measured[b]),
            "fallback": bool(self.fallback[b])}


def guarded_reconstruction(net: Network, height: np.ndarray, invalid: np.ndarray, cell_inputs: dict | None = None,
                           cfg: GuardrailCfg = GuardrailCfg()) -> Guarded:
  """The three guardrails around ``net`` on a batch of raw maps [B, NX, NY] (0 in invalid cells) and
  their cell inputs (by name, [B, NX, NY, ...]); the network runs only on the maps that do not fall back."""
  b = height.shape[0]
  cells = dict(cell_inputs or {})
  if not cfg.enabled:
    h, e = net(height, invalid, cells)
    zero = np.zeros(b, np.int64)
    return Guarded(h, e, np.zeros_like(invalid), zero, zero, zero, (~invalid).sum(axis=(1, 2)), np.zeros(b, bool))
  out_cells = outlier_cells(height, invalid, cfg)
  inv = invalid | out_cells
  h_in = np.where(inv, np.float32(0), height).astype(np.float32, copy=False)
  cells = {k: np.where(out_cells.reshape(out_cells.shape + (1,) * (v.ndim - 3)), 0, v).astype(v.dtype, copy=False)
           for k, v in cells.items()}
  measured = (~inv).sum(axis=(1, 2))
  fallback = measured < cfg.min_coverage * inv.shape[-2] * inv.shape[-1]
  res_h = h_in.copy()
  res_e = np.zeros(h_in.shape, np.float32)
  res_inv = inv.copy()
  clamped = np.zeros(b, np.int64)
  clamped_u = np.zeros(b, np.int64)
  run = np.flatnonzero(~fallback)
  if len(run):
    nh, ne = net(h_in[run], inv[run], {k: v[run] for k, v in cells.items()})
    off = cells.get("cell_offset")
    bh, cm, cu = bound_output(nh, h_in[run], inv[run], None if off is None else off[run], cfg)
    res_h[run], res_e[run], res_inv[run] = bh, ne, False
    clamped[run], clamped_u[run] = cm.sum(axis=(1, 2)), cu.sum(axis=(1, 2))
  return Guarded(res_h, res_e, res_inv, out_cells.sum(axis=(1, 2)), clamped, clamped_u, measured, fallback)

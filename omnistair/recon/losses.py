"""Region-decoupled hybrid loss (Sec. III-B-3, Eqs. (12)-(13)).

L_total = L_h + le * L_e + lr * L_r + ls * L_s + lg * L_g, every term switchable.

Masks come from the ground truth as in :mod:`omnistair.perception.metrics` (:mod:`omnistair.recon.sobel`):
``M_gt = ||Sobel(H_gt)||`` (m/m), ``M_edge = M_gt > EDGE_THRESHOLD``, ``M_flat = M_gt < FLAT_THRESHOLD``.

Height errors are expressed in ``height_unit`` metres (default 1 cm) so the terms have comparable
magnitudes; Sobel magnitudes are in m/m.

* ``L_h``: global height regression, mean over all cells of ``(e / u)^2`` with ``e = pred - gt``.
* ``L_e``: edge classification, binary cross-entropy of the edge logit against ``M_edge``.
* ``L_r``: edge-aware regression, mean of ``|e| / u`` over the cells of ``M_edge`` (0 if none).
* ``L_s``: smoothness in flat regions: for each pair of 4-neighbour cells both in ``M_flat``, the
  first-order difference of the prediction minus that of the ground truth,
  ``d = (dpred - dgt) / u``; ``L_s = mean |d| + mean d^2`` (0 if no pair). On a truly flat
  ground truth this is the plain L1 + L2 penalty on the prediction's differences.
* ``L_g``: adaptive gradient loss, Eq. (13):
  ``(1/N) sum (1 + alpha * M_gt) * |M_pred - M_gt|`` over all N cells.

Support-restricted structure terms (``support_radius``, an omnistair option; the paper has none):
``L_r``, ``L_s`` and ``L_g`` count only cells within ``support_radius`` cells (Chebyshev distance) of
a cell the input measured, and ``L_g`` averages over those cells instead of all N. Far from any
measurement the network is left to ``L_h``, whose optimum is the conditional mean, instead of being
pushed to commit to a sharp edge or a flat tread it has no evidence for.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import torch
import torch.nn.functional as F
import tyro

from omnistair.errors import UserError
from omnistair.grid import RESOLUTION
from omnistair.perception.metrics import EDGE_THRESHOLD, FLAT_THRESHOLD
from omnistair.recon import sobel

LOSS_TERMS = ("h", "e", "r", "s", "g")


@dataclass(frozen=True)
class LossConfig:
  """Terms and weights of L_total (Eq. (12))."""

  terms: Annotated[tuple[str, ...], tyro.conf.arg(name="losses")] = LOSS_TERMS
  """Enabled terms, a subset of h, e, r, s, g (comma or space separated)."""
  lambda_e: float = 1.0
  """Weight of L_e."""
  lambda_r: float = 1.0
  """Weight of L_r."""
  lambda_s: float = 5.0
  """Weight of L_s."""
  lambda_g: float = 5.0
  """Weight of L_g."""
  alpha: float = 1.0
  """Adaptive amplification of L_g on steep ground truth (Eq. (13))."""
  height_unit: float = 0.01
  """Metres per unit of height error in L_h, L_r, L_s."""
  edge_pos_weight: float = 1.0
  """BCE weight of the (rare) edge cells in L_e."""
  support_radius: int | None = None
  """Count L_r, L_s, L_g only within this many cells of a measured input cell (None: all, as the paper)."""

  def __post_init__(self):
    terms = tuple(t.strip() for item in self.terms for t in item.split(",") if t.strip())
    object.__setattr__(self, "terms", terms)  # frozen: "h,e" and ("h", "e") alike, normalised once here
    bad = [t for t in terms if t not in LOSS_TERMS]
    if bad or not terms or len(set(terms)) != len(terms):
      raise UserError(f"loss terms must be distinct members of {','.join(LOSS_TERMS)}; got {','.join(terms)!r}")
    for name in ("lambda_e", "lambda_r", "lambda_s", "lambda_g", "alpha"):
      if not getattr(self, name) >= 0.0:
        raise UserError(f"{name} must be >= 0, got {getattr(self, name)}")
    for name in ("height_unit", "edge_pos_weight"):
      if not getattr(self, name) > 0.0:
        raise UserError(f"{name} must be > 0, got {getattr(self, name)}")
    if self.support_radius is not None and self.support_radius < 0:
      raise UserError(f"support_radius must be >= 0 or None; got {self.support_radius}")


def sobel_magnitude(h: torch.Tensor, resolution: float = RESOLUTION) -> torch.Tensor:
  """||grad h||_2 of [B, NX, NY] maps (m/m, borders replicated); exact 0 with a zero gradient on flat maps."""
  return sobel.magnitude(*sobel.sobel_xy(h, resolution))


def edge_flat_masks(gt: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
  """(M_gt, M_edge, M_flat) of ground-truth maps [B, NX, NY] (the masks compare squares: :func:`sobel.exceeds`)."""
  gx, gy = sobel.sobel_xy(gt)
  return sobel.magnitude(gx, gy), sobel.exceeds(gx, gy, EDGE_THRESHOLD), sobel.below(gx, gy, FLAT_THRESHOLD)


def _masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
  n = mask.sum()
  return torch.where(n > 0, (x * mask).sum() / n.clamp(min=1), torch.zeros((), dtype=x.dtype, device=x.device))


def loss_h(pred: torch.Tensor, gt: torch.Tensor, unit: float) -> torch.Tensor:
  """L_h (Sec. III-B-3, term of Eq. (12)): global height regression, the mean over all cells of
  ((pred - gt) / unit)^2; [B, NX, NY] -> []."""
  return (((pred - gt) / unit) ** 2).mean()


def loss_e(edge_logit: torch.Tensor, edge: torch.Tensor, pos_weight: float = 1.0) -> torch.Tensor:
  """L_e (Sec. III-B-3, term of Eq. (12)): edge classification, binary cross-entropy of the edge logit
  against M_edge (edge cells weighted ``pos_weight``); [B, NX, NY] -> []."""
  pw = torch.tensor(pos_weight, dtype=edge_logit.dtype, device=edge_logit.device)
  return F.binary_cross_entropy_with_logits(edge_logit, edge.to(edge_logit.dtype), pos_weight=pw)


def loss_r(pred: torch.Tensor, gt: torch.Tensor, edge: torch.Tensor, unit: float) -> torch.Tensor:
  """L_r (Sec. III-B-3, term of Eq. (12)): edge-aware regression, the mean of |pred - gt| / unit over the
  cells of ``edge`` (M_edge), 0 without any; [B, NX, NY] -> []."""
  return _masked_mean((pred - gt).abs() / unit, edge.to(pred.dtype))


def loss_s(pred: torch.Tensor, gt: torch.Tensor, flat: torch.Tensor, unit: float) -> torch.Tensor:
  """L_s (Sec. III-B-3, term of Eq. (12)): smoothness, over the 4-neighbour pairs both in ``flat``
  (M_flat), mean |d| + mean d^2 of the first-order difference d of (pred - gt) / unit, 0 without any
  pair; [B, NX, NY] -> []."""
  err = (pred - gt) / unit
  dx = err[:, 1:, :] - err[:, :-1, :]
  dy = err[:, :, 1:] - err[:, :, :-1]
  fl = flat.to(pred.dtype)
  mx = fl[:, 1:, :] * fl[:, :-1, :]
  my = fl[:, :, 1:] * fl[:, :, :-1]
  n = mx.sum() + my.sum()
  l1 = (dx.abs() * mx).sum() + (dy.abs() * my).sum()
  l2 = (dx * dx * mx).sum() + (dy * dy * my).sum()
  return torch.where(n > 0, (l1 + l2) / n.clamp(min=1), torch.zeros((), dtype=pred.dtype, device=pred.device))


def loss_g(pred: torch.Tensor, m_gt: torch.Tensor, alpha: float, support: torch.Tensor | None = None) -> torch.Tensor:
  """L_g, Eq. (13): adaptive gradient loss, the mean of (1 + alpha M_gt) |M_pred - M_gt| over all cells
  (over the ``support`` cells when given); [B, NX, NY] -> []."""
  per_cell = (1.0 + alpha * m_gt) * (sobel_magnitude(pred) - m_gt).abs()  # [B, NX, NY]
  return per_cell.mean() if support is None else _masked_mean(per_cell, support.to(pred.dtype))


def support_mask(invalid: torch.Tensor, radius: int) -> torch.Tensor:
  """Cells within ``radius`` cells (Chebyshev) of a measured cell, bool [B, NX, NY] from the invalid
  mask [B, NX, NY] (nonzero = not measured)."""
  valid = (invalid == 0).to(torch.float32)[:, None]  # [B, 1, NX, NY]
  if radius == 0:
    return valid[:, 0] > 0
  return F.max_pool2d(valid, 2 * radius + 1, stride=1, padding=radius)[:, 0] > 0


def region_loss(pred: torch.Tensor, edge_logit: torch.Tensor, gt: torch.Tensor,
                cfg: LossConfig = LossConfig(),
                invalid: torch.Tensor | None = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
  """(L_total of Eq. (12), {term: value}) for predictions and ground truth [B, NX, NY]; only enabled terms
  are computed and summed. ``invalid`` (the input mask [B, NX, NY]) is needed with ``support_radius``."""
  m_gt, edge, flat = edge_flat_masks(gt)
  support, edge_r, flat_s = None, edge, flat
  if cfg.support_radius is not None:
    if invalid is None or invalid.shape != gt.shape:
      raise ValueError(f"support_radius needs the input invalid mask of shape {tuple(gt.shape)}; "
                       f"got {None if invalid is None else tuple(invalid.shape)}")
    support = support_mask(invalid, cfg.support_radius)
    edge_r, flat_s = edge & support, flat & support
  u = cfg.height_unit
  compute = {
    "h": lambda: loss_h(pred, gt, u),
    "e": lambda: loss_e(edge_logit, edge, cfg.edge_pos_weight),
    "r": lambda: loss_r(pred, gt, edge_r, u),
    "s": lambda: loss_s(pred, gt, flat_s, u),
    "g": lambda: loss_g(pred, m_gt, cfg.alpha, support),
  }
  weight = {"h": 1.0, "e": cfg.lambda_e, "r": cfg.lambda_r, "s": cfg.lambda_s, "g": cfg.lambda_g}
  terms = {t: compute[t]() for t in cfg.terms}
  total = sum(weight[t] * v for t, v in terms.items())
  return total, terms

"""Each loss term on hand-made maps: a single 0.1 m step along x and a flat plane."""

import math

import numpy as np
import pytest
import torch

from omnistair.grid import NX, NY
from omnistair.perception import metrics
from omnistair.recon import losses as L
from omnistair.recon import sobel

STEP_ROW = 14  # rows >= 14 are 0.1 m high; Sobel reads 4 * 0.1 / (8 * 0.05) = 1 m/m on rows 13, 14
LOSS_ALL = ("h", "e", "r", "s", "g")


def step_map(h: float = 0.1) -> torch.Tensor:
  m = torch.zeros(1, NX, NY, dtype=torch.float64)
  m[:, STEP_ROW:] = h
  return m


def flat_map() -> torch.Tensor:
  return torch.zeros(1, NX, NY, dtype=torch.float64)


def test_torch_sobel_equals_metrics_sobel_on_random_maps():
  rng = np.random.default_rng(0)
  h = rng.normal(scale=0.2, size=(5, NX, NY))
  ref = metrics.sobel_magnitude(h)
  got = L.sobel_magnitude(torch.from_numpy(h)).numpy()
  np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
  gx, gy = metrics.sobel_xy(h)
  tx, ty = sobel.sobel_xy(torch.from_numpy(h))
  np.testing.assert_allclose(tx.numpy(), gx, atol=1e-12)
  np.testing.assert_allclose(ty.numpy(), gy, atol=1e-12)


def test_sobel_of_single_step_and_plane_slope():
  m = L.sobel_magnitude(step_map())[0]
  assert torch.allclose(m[13], torch.ones(NY, dtype=m.dtype)) and torch.allclose(m[14], torch.ones(NY, dtype=m.dtype))
  assert float(m[:13].abs().max()) < 1e-12 and float(m[15:].abs().max()) < 1e-12
  x = torch.arange(NX, dtype=torch.float64)[:, None].expand(NX, NY) * 0.05 * 0.3  # slope 0.3 m/m
  inner = L.sobel_magnitude(x[None])[0, 1:-1]
  assert torch.allclose(inner, torch.full_like(inner, 0.3))


def test_sobel_magnitude_gradient_is_finite_on_a_flat_map():
  h = flat_map().requires_grad_(True)
  L.sobel_magnitude(h).sum().backward()
  assert torch.isfinite(h.grad).all() and float(h.grad.abs().max()) == 0.0


def test_masks_of_a_single_step():
  _, edge, flat = L.edge_flat_masks(step_map())
  assert int(edge.sum()) == 2 * NY and bool(edge[0, 13].all()) and bool(edge[0, 14].all())
  assert int(flat.sum()) == NX * NY - 2 * NY
  # numpy's masks equal torch's exactly here: the step's magnitudes are 0 and 1, far from either threshold
  ne, nf = metrics.edge_flat_masks(step_map().numpy())
  assert (ne == edge.numpy()).all() and (nf == flat.numpy()).all()


def test_loss_h_global_mse_in_height_units():
  gt = step_map()
  assert float(L.loss_h(gt + 0.01, gt, unit=0.01)) == pytest.approx(1.0)
  pred = gt.clone()
  pred[0, 3, 4] += 0.02
  assert float(L.loss_h(pred, gt, unit=0.01)) == pytest.approx(4.0 / (NX * NY))


def test_loss_e_bce_against_edge_mask():
  gt = step_map()
  _, edge, _ = L.edge_flat_masks(gt)
  zero = torch.zeros(1, NX, NY, dtype=torch.float64)
  assert float(L.loss_e(zero, edge)) == pytest.approx(math.log(2.0))
  logit = torch.where(edge, 3.0, -3.0).to(torch.float64)
  assert float(L.loss_e(logit, edge)) == pytest.approx(math.log1p(math.exp(-3.0)))
  # pos_weight multiplies only the edge cells' term: 40 of 560 cells at logit 0
  want = (2 * NY * 2.0 + (NX * NY - 2 * NY)) * math.log(2.0) / (NX * NY)
  assert float(L.loss_e(zero, edge, pos_weight=2.0)) == pytest.approx(want)


def test_loss_r_l1_inside_edge_mask_only():
  gt = step_map()
  _, edge, _ = L.edge_flat_masks(gt)
  pred = gt.clone()
  pred[0, 13] += 0.03  # 20 of the 40 edge cells are off by 3 cm
  pred[0, 0] += 0.5  # a flat-row error does not count
  assert float(L.loss_r(pred, gt, edge, unit=0.01)) == pytest.approx(20 * 3.0 / 40)
  _, edge_flat, _ = L.edge_flat_masks(flat_map())
  assert float(L.loss_r(flat_map() + 0.1, flat_map(), edge_flat, unit=0.01)) == 0.0  # no edge cells


def test_loss_s_on_a_flat_plane_checkerboard_and_offset():
  gt = flat_map()
  _, _, flat = L.edge_flat_masks(gt)
  i, j = torch.meshgrid(torch.arange(NX), torch.arange(NY), indexing="ij")
  checker = torch.where((i + j) % 2 == 0, 0.01, -0.01).to(torch.float64)[None]
  # every neighbour difference is +-2 units: |d| + d^2 = 2 + 4
  assert float(L.loss_s(checker, gt, flat, unit=0.01)) == pytest.approx(6.0)
  assert float(L.loss_s(gt + 0.05, gt, flat, unit=0.01)) == pytest.approx(0.0)  # constant offset is smooth


def test_loss_s_ignores_pairs_across_the_step():
  gt = step_map()
  _, _, flat = L.edge_flat_masks(gt)
  assert float(L.loss_s(gt, gt, flat, unit=0.01)) == 0.0
  pred = gt.clone()
  pred[0, 0] += 0.01  # row 0 raised 1 cm: 20 x-pairs (0, 1) with d = -1 -> |d| + d^2 = 2
  flat_rows = NX - 2
  n_pairs = (13 - 1) * NY + (NX - 15 - 1) * NY + flat_rows * (NY - 1)
  assert float(L.loss_s(pred, gt, flat, unit=0.01)) == pytest.approx(20 * 2.0 / n_pairs)


def test_loss_g_adaptive_gradient_on_step_and_plane():
  step, flat = step_map(), flat_map()
  m_flat, _, _ = L.edge_flat_masks(flat)
  m_step, _, _ = L.edge_flat_masks(step)
  assert float(L.loss_g(flat, m_flat, alpha=2.0)) == 0.0
  # a phantom step on a flat plane: |M_pred - 0| = 1 on 40 cells, weight 1
  assert float(L.loss_g(step, m_flat, alpha=2.0)) == pytest.approx(40 / (NX * NY))
  # a melted step: |0 - 1| = 1 on 40 cells, weight 1 + alpha * 1
  assert float(L.loss_g(flat, m_step, alpha=2.0)) == pytest.approx(40 * 3.0 / (NX * NY))


def test_region_loss_sums_enabled_terms_with_weights():
  gt = step_map()
  pred = gt + 0.01
  logit = torch.zeros_like(gt)
  cfg = L.LossConfig(terms=("h", "e", "r"), lambda_e=2.0, lambda_r=3.0)
  total, terms = L.region_loss(pred, logit, gt, cfg)
  assert set(terms) == {"h", "e", "r"}
  assert float(total) == pytest.approx(1.0 + 2.0 * math.log(2.0) + 3.0 * 1.0)
  total_h, terms_h = L.region_loss(pred, logit, gt, L.LossConfig(terms=("h",)))
  assert set(terms_h) == {"h"} and float(total_h) == pytest.approx(1.0)


def test_bad_loss_terms_are_rejected():
  from omnistair.errors import UserError

  with pytest.raises(UserError, match="distinct members of h,e,r,s,g; got 'h,x'"):
    L.LossConfig(terms=("h,x",))
  with pytest.raises(UserError, match="got ''"):
    L.LossConfig(terms=("",))


def measured_rows(rows: slice) -> torch.Tensor:
  """Invalid mask [1, NX, NY] with only the given rows measured."""
  inv = torch.ones(1, NX, NY, dtype=torch.float64)
  inv[0, rows] = 0.0
  return inv


def test_support_mask_dilates_the_measured_cells_by_the_radius():
  inv = torch.ones(1, NX, NY)
  inv[0, 5, 5] = 0.0
  assert int(L.support_mask(inv, 0).sum()) == 1
  assert int(L.support_mask(inv, 1).sum()) == 9 and bool(L.support_mask(inv, 1)[0, 4:7, 4:7].all())
  inv[0, 0, 0] = 0.0  # a corner cell: its 5 x 5 block is clipped to 3 x 3
  assert int(L.support_mask(inv, 2).sum()) == 25 + 9
  assert not bool(L.support_mask(torch.ones(1, NX, NY), 3).any())


def test_support_radius_drops_structure_errors_far_from_measurements():
  gt = step_map()
  logit = torch.zeros_like(gt)
  pred = gt.clone()
  pred[0, 13:15] = 0.05  # the step melted to a ramp: an error on both edge rows
  pred[0, 2, 3] += 0.02  # a bump on a flat row
  cfg = L.LossConfig(terms=LOSS_ALL)
  sup = L.LossConfig(terms=LOSS_ALL, support_radius=1)
  _, plain = L.region_loss(pred, logit, gt, cfg)
  # rows 20-27 measured: rows 19-27 are supported, neither the step nor the bump
  _, far = L.region_loss(pred, logit, gt, sup, invalid=measured_rows(slice(20, NX)))
  assert all(float(plain[t]) > 0 for t in "rsg")
  assert float(far["r"]) == 0.0 and float(far["s"]) == 0.0 and float(far["g"]) == 0.0
  assert float(far["h"]) == float(plain["h"]) and float(far["e"]) == float(plain["e"])  # h, e are global
  # rows 12-15 measured: rows 11-16 are supported, the whole step is; the bump is not
  _, near = L.region_loss(pred, logit, gt, sup, invalid=measured_rows(slice(12, 16)))
  assert float(near["r"]) == pytest.approx(float(plain["r"]))  # every edge cell is supported
  assert float(near["r"]) == pytest.approx(5.0)  # |0.05 - 0| and |0.05 - 0.1|: 5 units on all 40 edge cells
  # everything measured: identical to the unrestricted loss
  _, every = L.region_loss(pred, logit, gt, sup, invalid=torch.zeros_like(gt))
  for t in LOSS_ALL:
    assert float(every[t]) == pytest.approx(float(plain[t]))


def test_support_radius_needs_the_mask_and_a_non_negative_radius():
  gt = step_map()
  with pytest.raises(ValueError, match="invalid mask"):
    L.region_loss(gt, gt, gt, L.LossConfig(support_radius=1))
  with pytest.raises(ValueError, match="invalid mask"):
    L.region_loss(gt, gt, gt, L.LossConfig(support_radius=1), invalid=torch.zeros(1, NX, NY - 1))
  from omnistair.errors import UserError

  with pytest.raises(UserError, match="support_radius"):
    L.LossConfig(support_radius=-1)

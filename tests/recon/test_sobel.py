"""The torch Sobel operator shared by the losses and the stepping penalty, worked out by hand."""

import pytest
import torch

from omnistair.recon import sobel


def test_the_interior_sobel_of_a_plane_is_its_slope():
  i = torch.arange(5, dtype=torch.float64)[:, None]
  j = torch.arange(4, dtype=torch.float64)[None, :]
  plane = 0.05 * (0.3 * i - 0.2 * j)  # cells of 0.05 m: slope 0.3 along x, -0.2 along y
  gx, gy = sobel.sobel_interior(plane, 0.05)
  assert gx.shape == gy.shape == (3, 2)
  assert torch.allclose(gx, torch.full_like(gx, 0.3)) and torch.allclose(gy, torch.full_like(gy, -0.2))


def test_replicated_borders_read_half_a_step_at_the_edge_cells():
  h = torch.zeros(1, 4, 3, dtype=torch.float64)
  h[:, 2:] = 0.1  # a 0.1 m step between rows 1 and 2
  gx, gy = sobel.sobel_xy(h, 0.05)
  # rows 1 and 2 see (1 + 2 + 1) * 0.1 / (8 * 0.05) = 1 m/m across the whole row, borders replicated
  assert torch.allclose(gx[0, 1:3], torch.ones(2, 3, dtype=torch.float64))
  assert float(gx[0, [0, 3]].abs().max()) == 0.0 and float(gy.abs().max()) == 0.0


def test_thresholds_compare_squares_at_the_boundary():
  # 0.375^2 + 0.5^2 = 0.390625 = 0.625^2, every number a short binary fraction: exact in float32
  gx = torch.tensor([0.375, 0.375, 0.0])
  gy = torch.tensor([0.5, 0.5001, 0.0])  # magnitudes 0.625 (at the threshold), above it, 0
  assert sobel.exceeds(gx, gy, 0.625).tolist() == [False, True, False]
  assert sobel.below(gx, gy, 0.625).tolist() == [False, False, True]
  assert sobel.magnitude(gx, gy).tolist() == pytest.approx([0.625, 0.62508, 0.0], abs=1e-5)

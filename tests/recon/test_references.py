import numpy as np

from omnistair.grid import GRID, NX, NY
from omnistair.recon.references import raw_metrics, telea_inpaint


def _plane(slope=0.2):
  x = GRID.centers_xy()[..., 0]
  return (slope * x + 0.1).astype(np.float32)


def test_telea_fills_a_hole_in_a_plane_and_keeps_valid_cells():
  gt = _plane()
  invalid = np.zeros((NX, NY), bool)
  invalid[10:16, 6:12] = True
  raw = np.where(invalid, 0.0, gt).astype(np.float32)
  filled = telea_inpaint(raw, invalid)
  assert filled.shape == (NX, NY) and filled.dtype == np.float32
  np.testing.assert_array_equal(filled[~invalid], gt[~invalid])
  assert np.abs(filled[invalid] - gt[invalid]).max() < 0.02  # a 6 x 6 hole of a 0.2 m/m plane
  assert np.abs(raw[invalid] - gt[invalid]).max() > 0.1


def test_telea_batch_and_degenerate_frames():
  gt = np.stack([_plane()] * 3)
  invalid = np.zeros((3, NX, NY), bool)
  invalid[0] = True
  invalid[2, 3:5, 3:5] = True
  out = telea_inpaint(np.where(invalid, 0, gt), invalid)
  assert (out[0] == 0).all() and (out[1] == gt[1]).all()
  assert np.abs(out[2] - gt[2]).max() < 0.02


def test_raw_metrics_counts_valid_cells_only():
  gt = np.zeros((NX, NY), np.float32)
  invalid = np.zeros((NX, NY), bool)
  invalid[:, :10] = True
  raw = np.where(invalid, 0.0, 0.01).astype(np.float32)
  m = raw_metrics(raw, invalid, gt)
  assert m["coverage"] == 0.5
  assert abs(m["g_mse"] - 1e-4) < 1e-10 and abs(m["f_mae"] - 0.01) < 1e-8

"""Metrics on hand-made maps: a flat plane, a plane of known slope, one step."""

import math

import numpy as np
import pytest

from omnistair.grid import GRID, NX, NY
from omnistair.perception import metrics
from omnistair.perception.metrics import (EDGE_CLASSES, EDGE_THRESHOLD, REGION_CLASSES, edge_classes,
                                          edge_error_breakdown, edge_flat_masks, in_table2_units, map_metrics,
                                          region_classes, sobel_magnitude, squared_error_breakdown)

XS = GRID.centers_xy()[..., 0]


def test_plane_of_slope_s_reads_s():
  s = math.tan(0.2)
  g = sobel_magnitude(0.3 + s * XS)
  np.testing.assert_allclose(g[1:-1, 1:-1], s, atol=1e-12)


def test_step_edge_and_flat_masks():
  h = np.where(XS >= 0.0, 0.15, 0.0)
  edge, flat = edge_flat_masks(h)
  # the step lies between rows 13 and 14: Sobel responds on both, 0.15 * 4 / 0.4 = 1.5 m/m
  assert edge[13].all() and edge[14].all() and edge.sum() == 2 * GRID.ny
  assert flat[:12].all() and flat[16:].all() and not flat[13:15].any()
  assert np.isclose(sobel_magnitude(h)[13, 5], 1.5)
  # a 0.4 rad slope is no edge
  assert not edge_flat_masks(math.tan(0.4) * XS)[0].any()
  assert EDGE_THRESHOLD > math.tan(0.4)


def test_metrics_by_hand():
  gt = np.where(XS >= 0.0, 0.15, 0.0)
  pred = gt + 0.01
  m = map_metrics(pred, gt)
  assert np.isclose(m["g_mse"], 1e-4) and np.isclose(m["e_mae"], 0.01) and np.isclose(m["f_mae"], 0.01)
  assert np.isclose(m["f_rgh"], 0.0) and m["coverage"] == 1.0
  # an edge smeared over the flat side raises E-MAE and roughness
  smeared = gt.copy()
  smeared[14] = 0.075
  m2 = map_metrics(smeared, gt)
  assert np.isclose(m2["e_mae"], 0.075 / 2)
  t = in_table2_units(m)
  assert np.isclose(t["g_mse"], 1.0) and np.isclose(t["e_mae"], 1.0) and np.isclose(t["f_mae"], 10.0)


def test_raw_maps_are_scored_on_valid_cells_only():
  gt = np.zeros(GRID.shape)
  pred = np.zeros(GRID.shape)
  valid = np.ones(GRID.shape, bool)
  valid[5, 5] = False
  pred[5, 5] = 9.0  # garbage in an invalid cell does not count, nor does it fake roughness
  m = map_metrics(pred, gt, valid)
  assert m["g_mse"] == 0.0 and m["f_rgh"] == 0.0
  assert np.isclose(m["coverage"], 1 - 1 / 560)
  assert math.isnan(map_metrics(pred, gt, np.zeros(GRID.shape, bool))["g_mse"])


def test_edge_classes_one_step_ahead_by_hand():
  # a 0.15 m riser 0.2 m ahead of the robot, between rows 17 and 18 (x centres 0.175 and 0.225)
  gt = np.where(XS >= 0.2, 0.15, 0.0)
  invalid = XS >= 0.2  # the upper tread unseen
  cls = edge_classes(gt, invalid)
  assert set(cls) == set(EDGE_CLASSES)
  assert cls["ascending-lower-measured"][17].all() and cls["ascending-upper-unmeasured"][18].all()
  assert sum(m.sum() for m in cls.values()) == edge_flat_masks(gt)[0].sum() == 2 * GRID.ny
  # the same riser seen from the other side (the robot on the upper tread) is descending
  down = np.where(XS >= 0.2, 0.0, 0.15)
  cls = edge_classes(down, np.zeros_like(invalid))
  assert cls["descending-upper-measured"][17].all() and cls["descending-lower-measured"][18].all()
  # behind the robot (rows 9 and 10 at x = -0.225 and -0.175), rising towards -x, is ascending too
  back = edge_classes(np.where(XS < -0.2, 0.15, 0.0), np.zeros_like(invalid))
  assert back["ascending-upper-measured"][9].all() and back["ascending-lower-measured"][10].all()


def test_edge_error_breakdown_by_hand():
  gt = np.where(XS >= 0.2, 0.15, 0.0)
  invalid = XS >= 0.2
  pred = gt.copy()
  pred[18] -= 0.05  # the unseen upper edge row is 5 cm low; the measured lower row is exact
  b = edge_error_breakdown(pred, gt, invalid)
  up, lo = b["ascending-upper-unmeasured"], b["ascending-lower-measured"]
  assert np.isclose(up["cells"], 0.5) and np.isclose(up["e_mae"], 0.05) and np.isclose(up["error_share"], 1.0)
  assert np.isclose(lo["cells"], 0.5) and lo["e_mae"] == 0.0 and lo["error_share"] == 0.0
  assert np.isnan(b["descending-upper-measured"]["e_mae"]) and b["descending-upper-measured"]["cells"] == 0.0
  # the cell fractions weighted by class MAE give back E-MAE
  e_mae = map_metrics(pred, gt)["e_mae"]
  assert np.isclose(sum(v["cells"] * v["e_mae"] for v in b.values() if v["cells"]), e_mae)
  with pytest.raises(ValueError, match="invalid shape"):
    edge_classes(gt, invalid[:-1])


def test_edge_breakdown_signed_error_and_gross_share_by_hand():
  gt = np.where(XS >= 0.2, 0.15, 0.0)  # rows 17 (lower) and 18 (upper) are the edge rows, 20 cells each
  pred = gt.copy()
  pred[18, :5] = 0.0  # a quarter of the upper edge row put on the lower tread: 15 cm low
  pred[18, 5:] -= 0.01  # the rest 1 cm low
  pred[17] += 0.04  # the lower row 4 cm high: not gross (> 5 cm only)
  b = edge_error_breakdown(pred, gt, np.zeros(GRID.shape, bool))
  up, lo = b["ascending-upper-measured"], b["ascending-lower-measured"]
  assert np.isclose(up["signed"], -(5 * 0.15 + 15 * 0.01) / 20) and np.isclose(up["gross"], 0.25)
  assert np.isclose(lo["signed"], 0.04) and lo["gross"] == 0.0
  assert np.isnan(b["descending-upper-measured"]["signed"]) and np.isnan(b["descending-upper-measured"]["gross"])


def test_region_classes_partition_all_cells_and_bad_masks_are_named():
  gt = np.where(XS >= 0.2, 0.15, 0.0) + 0.2 * np.clip(XS + 0.3, 0.0, 0.2)  # a slope, then a riser
  inv = np.zeros(GRID.shape, bool)
  inv[::2] = True
  cls = region_classes(gt, inv)
  assert set(cls) == set(REGION_CLASSES)
  total = sum(m.astype(int) for m in cls.values())
  assert (total == 1).all()  # every cell in exactly one class
  assert cls["sloped-measured"].any() and cls["edge-unmeasured"].any()
  with pytest.raises(ValueError, match="invalid shape"):
    region_classes(gt, inv[:, :3])


def test_squared_error_parts_sum_to_g_mse():
  rng = np.random.default_rng(0)
  gt = np.broadcast_to(np.where(XS >= 0.2, 0.15, 0.0), (3,) + GRID.shape)
  pred = gt + rng.normal(0, 0.02, gt.shape)
  inv = rng.random(gt.shape) < 0.4
  b = squared_error_breakdown(pred, gt, inv)
  np.testing.assert_allclose(sum(v["cells"] * v["mse"] for v in b.values() if v["cells"]),
                             map_metrics(pred, gt)["g_mse"])
  np.testing.assert_allclose(sum(v["error_share"] for v in b.values()), 1.0)


def test_metric_sums_pool_to_map_metrics_per_map_and_over_maps():
  rng = np.random.default_rng(3)
  gt = np.zeros((4, NX, NY))
  gt[:, 14:] = 0.15  # one 0.15 m step
  pred = gt + rng.normal(scale=0.02, size=gt.shape)
  valid = rng.random(gt.shape) > 0.3
  sums = metrics.metric_sums(pred, gt, valid)
  assert all(v.shape == (4,) for v in sums.values())
  pooled = metrics.metrics_from_sums({k: v.sum() for k, v in sums.items()})
  whole = metrics.map_metrics(pred, gt, valid)
  for k in metrics.METRIC_PARTS:
    assert float(pooled[k]) == pytest.approx(whole[k], rel=1e-12)
  one = metrics.metrics_from_sums({k: v[1] for k, v in sums.items()})
  assert float(one["e_mae"]) == pytest.approx(metrics.map_metrics(pred[1], gt[1], valid[1])["e_mae"], rel=1e-12)
  flat = metrics.metrics_from_sums(metrics.metric_sums(np.zeros((NX, NY)), np.zeros((NX, NY))))
  assert np.isnan(flat["e_mae"]) and flat["g_mse"] == 0.0  # no edge cells: NaN, not 0

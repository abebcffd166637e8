"""recon eval's groupings: by terrain family, by input coverage and by edge class, scored from one prediction."""

import numpy as np

from omnistair.grid import GRID
from omnistair.recon.dataset import FrameArrays
from omnistair.perception.metrics import EDGE_CLASSES, REGION_CLASSES
from omnistair.recon.evaluate import (coverage_groups, edge_markdown, edge_scores, evaluate, grouped_scores,
                                      pooled_classes, region_markdown, region_scores)


def _frames(valid_fractions):
  n = len(valid_fractions)
  inv = np.ones((n,) + GRID.shape, bool)
  for k, f in enumerate(valid_fractions):
    inv[k].flat[:int(round(f * (GRID.nx * GRID.ny)))] = False
  z = np.zeros((n,) + GRID.shape, np.float32)
  return FrameArrays(z, inv, z.copy(), np.zeros_like(inv), np.zeros(n, np.int32), np.zeros(n, np.float32))


def test_coverage_bins_by_hand():
  fr = _frames([0.0, 0.05, 0.1, 0.45, 0.6, 1.0])
  assert coverage_groups(fr).tolist() == ["0.00-0.05", "0.05-0.20", "0.05-0.20", "0.40-0.60", "0.60-1.00",
                                          "0.60-1.00"]


def test_grouped_scores_pool_the_cells_of_each_group():
  fr = _frames([0.0, 0.0, 1.0])
  pred = np.zeros((3,) + GRID.shape)
  pred[0] = 0.02  # the two empty frames: errors 2 cm and 0 -> G-MSE 2e-4 over both
  g = grouped_scores(pred, fr, coverage_groups(fr), "net")
  assert g["0.00-0.05"]["frames"] == 2 and g["0.60-1.00"]["frames"] == 1
  np.testing.assert_allclose(g["0.00-0.05"]["rows"]["net"]["g_mse"], 0.5 * 0.02 ** 2)
  np.testing.assert_allclose(g["0.00-0.05"]["table2"]["net"]["g_mse"], 2.0)
  assert g["0.60-1.00"]["rows"]["net"]["g_mse"] == 0.0


def test_evaluate_groups_by_family_and_coverage_with_one_prediction(synthetic_data):
  calls = []

  def predictor(raw, inv, cell_inputs=None):
    calls.append(len(raw))
    return np.where(inv, 0.0, raw), np.zeros_like(raw)

  res = evaluate(predictor, str(synthetic_data), splits=("test",), name="net", references=False)
  t = res["test"]
  assert calls == [t["frames"]]  # the groups reuse the split's prediction
  for key in ("families", "coverage"):
    assert sum(d["frames"] for d in t[key].values()) == t["frames"]
  assert set(t["edges"]) == set(EDGE_CLASSES) and set(t["regions"]) == set(REGION_CLASSES)
  np.testing.assert_allclose(sum(v["cells"] * v["mse"] for v in t["regions"].values() if v["cells"]),
                             t["rows"]["net"]["g_mse"])  # the region parts sum to G-MSE
  held = evaluate(predictor, str(synthetic_data), splits=("heldout",), name="net", references=False)["heldout"]
  edges = held["edges"]  # the held-out stairs have edge cells (the synthetic test split is flat)
  np.testing.assert_allclose(sum(v["cells"] for v in edges.values()), 1.0)
  np.testing.assert_allclose(sum(v["cells"] * v["e_mae"] for v in edges.values() if v["cells"]),
                             held["rows"]["net"]["e_mae"])


def test_edge_scores_give_raw_beside_the_network_on_measured_cells_only():
  xs = GRID.centers_xy()[..., 0]
  gt = np.where(xs >= 0.2, 0.15, 0.0).astype(np.float32)[None]
  inv = (xs >= 0.2)[None]
  raw = np.where(inv, 0.0, gt + 0.01).astype(np.float32)  # measured lower tread 1 cm high
  fr = FrameArrays(raw, inv, gt, np.zeros_like(inv), np.zeros(1, np.int32), np.zeros(1, np.float32))
  e = edge_scores(gt.copy(), fr)  # a perfect network
  lo, up = e["ascending-lower-measured"], e["ascending-upper-unmeasured"]
  assert lo["e_mae"] == 0.0 and np.isclose(lo["raw_e_mae"], 0.01)
  assert up["e_mae"] == 0.0 and np.isnan(up["raw_e_mae"])
  md = edge_markdown(e)
  # cells, E-MAE, signed, share > 5 cm, share of error, then the raw map's E-MAE, signed, share > 5 cm
  assert np.isclose(lo["raw_signed"], 0.01) and lo["raw_gross"] == 0.0 and np.isnan(up["raw_signed"])
  assert "| ascending-lower-measured | 0.50 | 0.00 | 0.00 | 0.00 | n/a | 1.00 | 1.00 | 0.00 |" in md
  assert "| all measured | 0.50 | 0.00 | 0.00 | 0.00 | n/a | 1.00 | 1.00 | 0.00 |" in md
  assert "| all unmeasured | 0.50 | 0.00 | 0.00 | 0.00 | n/a | n/a | n/a | n/a |" in md


def test_pooled_edge_classes_weight_by_cells():
  edges = {"ascending-upper-measured": {"cells": 0.2, "e_mae": 0.01, "error_share": 0.1, "raw_e_mae": 0.02},
           "descending-lower-measured": {"cells": 0.2, "e_mae": 0.03, "error_share": 0.3, "raw_e_mae": 0.04},
           "ascending-upper-unmeasured": {"cells": 0.6, "e_mae": 0.02, "error_share": 0.6, "raw_e_mae": float("nan")},
           "descending-lower-unmeasured": {"cells": 0.0, "e_mae": float("nan"), "error_share": 0.0,
                                           "raw_e_mae": float("nan")}}
  p = pooled_classes(edges, "e_mae")
  np.testing.assert_allclose([p["all measured"][k] for k in ("cells", "e_mae", "error_share", "raw_e_mae")],
                             [0.4, 0.02, 0.4, 0.03])
  np.testing.assert_allclose([p["all unmeasured"][k] for k in ("cells", "e_mae", "error_share")], [0.6, 0.02, 0.6])
  assert np.isnan(p["all unmeasured"]["raw_e_mae"])


def test_region_scores_split_g_mse_by_hand():
  xs = GRID.centers_xy()[..., 0]
  gt = np.where(xs >= 0.2, 0.15, 0.0).astype(np.float32)[None]  # one riser: 2 edge columns of 28
  inv = np.zeros_like(gt, bool)
  inv[0, :4] = True  # the 4 rearmost rows (flat, lower tread) are unmeasured
  raw = np.where(inv, 0.0, gt).astype(np.float32)
  fr = FrameArrays(raw, inv, gt, np.zeros_like(inv), np.zeros(1, np.int32), np.zeros(1, np.float32))
  pred = gt.copy()
  pred[0, :4] += 0.02  # 2 cm wrong on the unmeasured flat cells only
  r = region_scores(pred, fr)
  n = GRID.nx * GRID.ny
  fu, em = r["flat-unmeasured"], r["edge-measured"]
  assert np.isclose(fu["cells"], 4 * GRID.ny / n) and np.isclose(fu["mse"], 0.02 ** 2) and fu["error_share"] == 1.0
  assert np.isnan(fu["raw_mse"])
  assert np.isclose(em["cells"], 2 * GRID.ny / n) and em["mse"] == 0.0 and em["raw_mse"] == 0.0
  assert r["edge-unmeasured"]["cells"] == 0.0 and np.isnan(r["edge-unmeasured"]["mse"])
  assert r["sloped-measured"]["cells"] == 0.0  # a riser has no cells between the thresholds
  # 4 of 28 rows at 4e-4 m^2 -> G-MSE part 4 / 28 * 4 = 0.571 (x1e-4)
  md = region_markdown(r)
  assert "| flat-unmeasured | 0.14 | 4.00 | 0.57 | 1.00 | n/a |" in md
  assert "| all unmeasured | 0.14 | 4.00 | 0.57 | 1.00 | n/a |" in md

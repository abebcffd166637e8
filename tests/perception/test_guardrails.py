"""EGAU's guardrails on maps built by hand: outlier cells, the bound at measured cells, the coverage fallback."""

import numpy as np
import pytest

from omnistair.grid import GRID, NX, NY
from omnistair.perception.guardrails import (REPORT_KEYS, GuardrailCfg, bound_output, edge_bounds,
                                             guarded_reconstruction, measured_bounds, neighbour_stats, outlier_cells)
from omnistair.perception.local_map import LocalMap
from omnistair.perception.recon_onnx import SHIPPED_MODEL, ReconRunner

X = GRID.x_centers()  # [NX] cell-centre x (m)
Y = GRID.y_centers()  # [NY]
ZERO_OFFSET = np.zeros((NX, NY, 2), np.float32)


@pytest.fixture(scope="module")
def runner():
  assert SHIPPED_MODEL.exists()
  return ReconRunner(SHIPPED_MODEL, num_threads=1)


def local(height, invalid, offset=ZERO_OFFSET) -> LocalMap:
  h = np.where(invalid, 0.0, height).astype(np.float32)
  return LocalMap(h, np.asarray(invalid, bool), 1.0, {"cell_offset": offset})


def flat(value=0.0) -> np.ndarray:
  return np.full((NX, NY), value, np.float32)


def step_map(riser: float, axis: str = "x") -> np.ndarray:
  """Floor 0 behind the line x = 0 (or y = 0, or the diagonal x + y = 0), a tread ``riser`` high beyond it."""
  xx, yy = np.meshgrid(X, Y, indexing="ij")
  ahead = {"x": xx > 0, "y": yy > 0, "diagonal": xx + yy > 0}[axis]
  return np.where(ahead, riser, 0.0).astype(np.float32)


class CountingNet:
  """A stand-in network: returns a constant map, records the batch sizes it was called with."""

  def __init__(self, value=0.0):
    self.value, self.calls = value, []

  def __call__(self, h, inv, cells):
    self.calls.append(len(h))
    return np.full(h.shape, self.value, np.float32), np.full(h.shape, 0.5, np.float32)


# --- rule 1: outlier cells -------------------------------------------------------------------------------------

def test_neighbour_stats_worked_by_hand():
  h = np.zeros((NX, NY), np.float32)
  inv = np.ones((NX, NY), bool)
  # around (5, 5): neighbours (4, 4) = 0.1, (4, 5) = 0.29, (6, 6) = 0.2 measured; (5, 5) itself 0.25; (7, 5) = 0.26
  for (i, j), v in {(4, 4): 0.1, (4, 5): 0.29, (6, 6): 0.2, (5, 5): 0.25, (7, 5): 0.26}.items():
    h[i, j], inv[i, j] = v, False
  median, count, agree = neighbour_stats(h, inv, agree_tol=0.05)
  assert count[5, 5] == 3 and median[5, 5] == pytest.approx(0.2)  # median of 0.1, 0.2, 0.29
  assert agree[5, 5] == 3  # within 2 cells and 5 cm of 0.25: 0.29, 0.2, 0.26 (0.1 is not)
  assert count[0, 0] == 0 and np.isnan(median[0, 0]) and agree[0, 0] == 0
  # an even count: the mean of the two middle values; (4, 5)'s measured neighbours are (4, 4) and (5, 5)
  assert count[4, 5] == 2 and median[4, 5] == pytest.approx((0.1 + 0.25) / 2)


def test_a_single_outlier_in_a_flat_map_is_rejected_and_the_output_stays_flat(runner):
  h = flat()
  h[14, 10] = -1.7
  inv = np.zeros((NX, NY), bool)
  assert outlier_cells(h, inv).sum() == 1 and outlier_cells(h, inv)[14, 10]
  bare = runner.run(h, inv, {"cell_offset": ZERO_OFFSET}).height
  assert bare.min() < -0.3  # what the issue reports: the bare network follows the outlier
  rec, _ = runner.reconstruct(local(h, inv))
  g = rec.info["guardrails"]
  assert g["outliers"] == 1 and not g["fallback"] and rec.info["reconstructed"]
  assert rec.coverage == 1.0 and np.abs(rec.height).max() < 0.02  # flat within 2 cm, the outlier cell included


def test_a_pair_of_outliers_is_rejected_too():
  h = flat(0.05)
  h[10, 7] = h[10, 8] = -1.7  # they agree with each other, with nothing else
  assert np.argwhere(outlier_cells(h, np.zeros((NX, NY), bool))).tolist() == [[10, 7], [10, 8]]


@pytest.mark.parametrize("riser", [0.10, 0.18, 0.25, -0.18])
@pytest.mark.parametrize("axis", ["x", "y", "diagonal"])
def test_real_stair_edges_are_never_rejected(riser, axis):
  h = step_map(riser, axis)
  full = np.zeros((NX, NY), bool)
  assert not outlier_cells(h, full).any()  # both sides measured
  rng = np.random.default_rng(7)
  noisy = (h + rng.normal(0, 0.01, h.shape)).astype(np.float32)
  holes = rng.random((NX, NY)) < 0.6  # 60 % unmeasured, 1 cm range noise
  assert not outlier_cells(np.where(holes, 0, noisy), holes).any()


def test_box_tops_and_strips_taller_than_a_riser_are_kept():
  """A 0.4 m box (above max_step): its corner cells sit beside 5 floor cells and 3 of their own height."""
  h = flat()
  h[10:14, 8:12] = 0.4
  inv = np.zeros((NX, NY), bool)
  assert not outlier_cells(h, inv).any()
  strip = flat()
  strip[20, :] = 0.4  # a one-cell strip: its end cells at the grid's border have 2 of their height within 2 cells
  assert not outlier_cells(strip, inv).any()


def test_isolated_cells_are_judged_against_the_support_height():
  cfg = GuardrailCfg()
  h = flat()
  inv = np.ones((NX, NY), bool)
  near = (14, 10)  # 0.035 m from the origin: allowance 0.35 + 0.035 = 0.385 m
  far = (27, 19)  # (0.675, 0.475): 0.825 m, allowance 1.175 m
  for (i, j), v in {near: 1.5, far: 0.9, (0, 0): -1.3, (3, 15): 0.2}.items():
    h[i, j], inv[i, j] = v, False
  r = np.hypot(X[0], Y[0])
  assert 1.3 > cfg.support_margin + cfg.support_grade * r  # (0, 0) is beyond its allowance
  out = outlier_cells(h, inv, cfg)
  assert np.argwhere(out).tolist() == [[0, 0], [14, 10]]  # the 0.9 m far ahead and the 0.2 m are plausible


def test_rejected_cells_become_unmeasured_with_zero_cell_inputs():
  h = flat()
  h[5, 5] = 2.0
  inv = np.zeros((1, NX, NY), bool)
  seen = {}

  def net(hh, ii, cells):
    seen.update(h=hh.copy(), inv=ii.copy(), off=cells["cell_offset"].copy())
    return hh, np.zeros_like(hh)

  off = np.full((1, NX, NY, 2), 0.1, np.float32)
  g = guarded_reconstruction(net, h[None], inv, {"cell_offset": off})
  assert seen["inv"][0, 5, 5] and seen["h"][0, 5, 5] == 0 and (seen["off"][0, 5, 5] == 0).all()
  assert seen["inv"].sum() == 1 and (seen["off"][0, 5, 6] == 0.1).all()
  assert g.outliers.tolist() == [1] and g.measured.tolist() == [NX * NY - 1]


# --- rule 2: the bound at measured cells ---------------------------------------------------------------------

def test_a_measured_row_at_0355_keeps_its_height(runner):
  """The issue's grated edge: a measured 0.355 m row beside lower cells, nothing measured beyond it."""
  row = (X > 0.2) & (X < 0.25)  # one row, x = 0.225 m
  h = np.where(X[:, None] > 0.2, 0.355, 0.0) * np.ones((NX, NY), np.float32)
  inv = np.broadcast_to((X > 0.25)[:, None], (NX, NY)).copy()
  bare = runner.run(np.where(inv, 0, h).astype(np.float32), inv, {"cell_offset": ZERO_OFFSET}).height
  assert bare[row].min() < 0.355 - 0.1  # the bare network pulls the row down
  rec, _ = runner.reconstruct(local(h, inv))
  g = rec.info["guardrails"]
  assert g["outliers"] == 0 and not g["fallback"] and g["clamped"] >= 1
  b = GuardrailCfg().measured_bound
  assert np.abs(rec.height[row] - 0.355).max() <= b + 1e-6
  lower = X < 0.2
  assert np.abs(rec.height[lower] - 0.0).max() <= b + 1e-6  # every measured cell within its bound


def test_bounds_by_hand():
  cfg = GuardrailCfg(measured_bound=0.03, off_centre_bound=0.25, centre_offset=0.25)
  h = flat(0.1)
  inv = np.zeros((NX, NY), bool)
  inv[0, 0] = True
  off = np.zeros((NX, NY, 2), np.float32)
  off[3, 3] = (0.2, 0.2)  # 0.28 cells from the centre: off centre
  off[4, 4] = (0.2, 0.1)  # 0.22: centred
  b = measured_bounds(inv, off, cfg)
  assert b[3, 3] == pytest.approx(0.25) and b[4, 4] == pytest.approx(0.03) and np.isinf(b[0, 0])
  assert np.allclose(measured_bounds(inv, None, cfg)[~inv], 0.25)  # no offsets: the loose bound everywhere
  out = flat(-0.5)
  res, moved, moved_u = bound_output(out, h, inv, off, cfg)
  assert res[3, 3] == pytest.approx(0.1 - 0.25) and res[4, 4] == pytest.approx(0.1 - 0.03) and res[0, 0] == -0.5
  assert moved.sum() == NX * NY - 1 and moved_u.sum() == 0
  # the optional range bound of unmeasured cells: measured 0.1 everywhere, margin 0.2 -> [-0.1, 0.3]
  res, _, moved_u = bound_output(out, h, inv, off, GuardrailCfg(unmeasured_margin=0.2))
  assert res[0, 0] == pytest.approx(-0.1) and moved_u.sum() == 1
  none = np.ones((NX, NY), bool)  # nothing measured: no range to keep to, nothing moved
  res, moved, moved_u = bound_output(out, np.zeros_like(h), none, None, GuardrailCfg(unmeasured_margin=0.2))
  assert np.array_equal(res, out) and moved.sum() == moved_u.sum() == 0


def test_edge_bound_by_hand():
  """A 0.15 m riser between rows i0 (x < 0) and i1; the output is the exact step but at a few cells, each two
  columns from the next, so that every cell of rows i0 and i1 keeps a Sobel slope of 1.1-1.85 m/m (> 0.5: an
  edge cell) and every other cell one of at most 0.4 m/m (beside the 8 cm floor cell)."""
  i0 = int(np.flatnonzero(X < 0)[-1])
  i1 = i0 + 1
  h = step_map(0.15)
  inv = np.zeros((NX, NY), bool)
  off = np.zeros((NX, NY, 2), np.float32)
  out = h.copy()
  out[i1, 2] = 0.18  # upper cell, centred: rises 3 cm -> held at its reading 0.15 (edge_rise 0)
  out[i1, 6] = 0.11  # upper cell, centred: falls 4 cm -> held at 0.15 (returns not uphill: edge_drop 0)
  out[i1, 10], off[i1, 10] = 0.07, (-0.3, 0.0)  # off centre (0.3 cells) downhill: no sliver -> 0.15
  out[i1, 14], off[i1, 14] = 0.22, (0.0, 0.3)  # off centre across the slope: may not rise -> 0.15 (old: 0.22)
  out[i1, 18], off[i1, 18] = 0.11, (0.0, 0.3)  # ... nor fall (a grating's bars) -> 0.15
  h[i0, 4], out[i0, 4], off[i0, 4] = 0.15, 0.02, (0.2, 0.0)  # a lower cell reading the upper tread, returns
  # 0.2 cells uphill (+x, centred by the 0.25 limit): may fall by 0.25 -> 0.02 kept (the old bound: 0.10)
  h[i0, 8], out[i0, 8], off[i0, 8] = 0.15, 0.02, (-0.2, 0.0)  # the same with its returns downhill -> 0.15
  out[2, 10], out[2, 12] = 0.03, 0.08  # flat floor, slope 0: the centred bound 0.05 -> 0.03 and 0.05
  cfg = GuardrailCfg()
  edge, drop, rise = edge_bounds(out, inv, off, cfg)
  assert edge[[i0, i1]].all() and edge.sum() == 2 * NY  # the rows beside the riser, nothing else
  assert drop[i0, 4] == pytest.approx(0.25) and drop[i1, 6] == drop[i0, 8] == drop[i1, 10] == drop[i1, 14] == 0
  res, moved, _ = bound_output(out, h, inv, off, cfg)
  want = {(i1, 2): 0.15, (i1, 6): 0.15, (i1, 10): 0.15, (i1, 14): 0.15, (i1, 18): 0.15, (i0, 4): 0.02, (i0, 8): 0.15,
          (2, 10): 0.03, (2, 12): 0.05}
  for (i, j), v in want.items():
    assert res[i, j] == pytest.approx(v, abs=1e-6), (i, j)
  assert moved.sum() == 7  # (i1, 2), (i1, 6), (i1, 10), (i1, 14), (i1, 18), (i0, 8), (2, 12)
  # without cell_offset an edge cell may fall by the riser bound, and still not rise
  res, _, _ = bound_output(out, h, inv, None, cfg)
  assert res[i1, 6] == pytest.approx(0.11) and res[i1, 2] == pytest.approx(0.15) and res[2, 12] == pytest.approx(0.08)
  # edge_slope None: the symmetric bounds alone
  res, _, _ = bound_output(out, h, inv, off, GuardrailCfg(edge_slope=None))
  assert res[i1, 2] == pytest.approx(0.18) and res[i1, 6] == pytest.approx(0.11) and res[i0, 4] == pytest.approx(0.10)


def test_unbounded_config_leaves_the_output_alone():
  out = np.random.default_rng(0).normal(0, 1, (NX, NY)).astype(np.float32)
  res, moved, _ = bound_output(out, flat(), np.zeros((NX, NY), bool), None,
                               GuardrailCfg(measured_bound=None, off_centre_bound=None, edge_slope=None))
  assert np.array_equal(res, out) and not moved.any()


# --- rule 3: the coverage fallback ---------------------------------------------------------------------------

@pytest.mark.parametrize("heights", [(0.0, 0.0), (0.1, 0.3)])
def test_two_measured_cells_fall_back_to_the_raw_map(runner, heights):
  h = flat()
  inv = np.ones((NX, NY), bool)
  (h[14, 10], h[14, 11]), inv[14, 10], inv[14, 11] = heights, False, False
  rec, edge = runner.reconstruct(local(h, inv))
  g = rec.info["guardrails"]
  assert g["fallback"] and g["measured"] == 2 and not rec.info["reconstructed"]
  assert np.array_equal(rec.invalid, inv) and np.array_equal(rec.height, h)  # the raw map and its mask, 0 in holes
  assert (edge == 0).all()  # and no step built: every other cell is 0 (the policy's value for a hole)


def test_fallback_maps_skip_the_network_and_the_rest_of_the_batch_runs():
  h = np.zeros((3, NX, NY), np.float32)
  inv = np.zeros((3, NX, NY), bool)
  inv[1] = True  # nothing measured
  inv[2] = True
  inv[2, :2, :3] = False  # 6 of 560 cells: 1.07 %, just above the 1 % threshold
  net = CountingNet(0.01)
  g = guarded_reconstruction(net, h, inv, None)
  assert net.calls == [2] and g.fallback.tolist() == [False, True, False]
  assert np.array_equal(g.invalid[1], inv[1]) and (g.height[1] == 0).all() and (g.edge_prob[1] == 0).all()
  assert not g.invalid[0].any() and not g.invalid[2].any() and (g.edge_prob[[0, 2]] == 0.5).all()
  assert g.measured.tolist() == [NX * NY, 0, 6]
  assert set(g.report(1)) == set(REPORT_KEYS) and g.report(1)["fallback"] is True


def test_an_all_fallback_batch_never_calls_the_network():
  net = CountingNet()
  g = guarded_reconstruction(net, np.zeros((2, NX, NY), np.float32), np.ones((2, NX, NY), bool))
  assert net.calls == [] and g.fallback.all()
  empty = guarded_reconstruction(net, np.zeros((0, NX, NY), np.float32), np.ones((0, NX, NY), bool))
  assert empty.height.shape == (0, NX, NY) and empty.fallback.shape == (0,) and net.calls == []


def test_empty_map_falls_back_and_every_report_value_is_an_int_or_bool(runner):
  rec, _ = runner.reconstruct(LocalMap.empty(0.5))
  g = rec.info["guardrails"]
  assert tuple(g) == REPORT_KEYS and g["fallback"] and g["measured"] == 0
  assert all(type(v) in (int, bool) for v in g.values())
  assert rec.coverage == 0.0 and (rec.height == 0).all()


# --- the runner --------------------------------------------------------------------------------------------

def test_disabled_guardrails_are_the_bare_network(runner):
  rng = np.random.default_rng(3)
  h = step_map(0.18)
  inv = rng.random((NX, NY)) < 0.5
  lm = local(h, inv)
  bare = runner.run(lm.height, lm.invalid, lm.info)
  off = GuardrailCfg(enabled=False)
  rec, edge = runner.reconstruct(lm, off)
  assert np.array_equal(rec.height, bare.height) and np.array_equal(edge, bare.edge_prob)
  assert rec.info["guardrails"] == {"enabled": False, "outliers": 0, "clamped": 0, "clamped_unmeasured": 0,
                                    "measured": int((~inv).sum()), "fallback": False}
  silent = ReconRunner(SHIPPED_MODEL, num_threads=1, guardrails=off)  # the runner's own setting
  assert np.array_equal(silent.reconstruct(lm)[0].height, bare.height)


def test_guarded_output_is_the_bare_output_bounded(runner):
  """On a clean map nothing is rejected: the result is the bare network, clipped at measured cells (one-sided
  at its edges)."""
  rng = np.random.default_rng(4)
  h = (step_map(0.15, "diagonal") + rng.normal(0, 0.005, (NX, NY))).astype(np.float32)
  inv = rng.random((NX, NY)) < 0.4
  lm = local(h, inv)
  bare = runner.run(lm.height, lm.invalid, lm.info).height
  rec, _ = runner.reconstruct(lm)
  b = GuardrailCfg().measured_bound
  edge, drop, rise = edge_bounds(bare, inv, ZERO_OFFSET, GuardrailCfg())
  assert edge.any() and not (edge & inv).any()
  lo, hi = np.where(edge, lm.height - drop, lm.height - b), np.where(edge, lm.height + rise, lm.height + b)
  want = np.where(inv, bare, np.clip(bare, lo, hi))
  np.testing.assert_allclose(rec.height, want, atol=1e-6)
  assert rec.info["guardrails"]["clamped"] == int((want != bare).sum())


def test_batched_run_guarded_matches_single_maps(runner):
  rng = np.random.default_rng(5)
  hs = np.stack([step_map(0.18), flat(), step_map(0.1, "y")]).astype(np.float32)
  inv = rng.random(hs.shape) < 0.5
  inv[1] = True
  inv[1, 3, 3] = False  # one measured cell: falls back
  hs[0, 2, 2], inv[0, 2, 2] = -1.0, False  # an outlier
  hs = np.where(inv, 0, hs).astype(np.float32)
  off = np.zeros(hs.shape + (2,), np.float32)
  g = runner.run_guarded(hs, inv, {"cell_offset": off})
  for k in range(3):
    rec, edge = runner.reconstruct(LocalMap(hs[k], inv[k], 0.0, {"cell_offset": off[k]}))
    np.testing.assert_allclose(rec.height, g.height[k], atol=1e-5)
    assert rec.info["guardrails"] == g.report(k)
  assert g.fallback.tolist() == [False, True, False] and g.outliers.tolist() == [1, 0, 0]


def test_the_config_refuses_nonsense():
  for kw in ({"max_step": -0.1}, {"measured_bound": -0.01}, {"min_coverage": 1.5}, {"min_agree": 30},
             {"centre_offset": float("nan")}, {"edge_slope": -0.5}, {"edge_rise": -0.01}, {"edge_drop": float("nan")}):
    with pytest.raises(ValueError, match="GuardrailCfg"):
      GuardrailCfg(**kw)

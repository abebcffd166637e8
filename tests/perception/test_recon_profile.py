"""Per-op and per-level profile of a reconstruction ONNX (omnistair.perception.recon_profile)."""

import numpy as np
import pytest

from omnistair.grid import GRID
from omnistair.perception.recon_profile import random_inputs, random_sparse_maps, summarize_profile


def _node(op: str, ts: int, dur: int, ins: list, outs: list) -> dict:
  return {"cat": "Node", "name": f"n{ts}_kernel_time", "ts": ts, "dur": dur,
          "args": {"op_name": op, "input_type_shape": [{"float": d} for d in ins],
                   "output_type_shape": [{"float": d} for d in outs]}}


def test_two_runs_after_one_warm_up_give_per_run_times_and_a_level_rate_worked_out_by_hand():
  events = []
  for k, t0 in enumerate((0, 100, 200)):  # three runs; the first is the warm-up
    events.append({"name": "model_run", "ts": t0, "dur": 90 + k})
    events.append(_node("Conv", t0 + 1, 40 + 100 * (k == 0), [[1, 16, 28, 20], [32, 16, 3, 3], [32]],
                        [[1, 32, 28, 20]]))
    events.append(_node("Concat", t0 + 50, 6, [[1, 32, 28, 20]] * 2, [[1, 64, 28, 20]]))
  res = summarize_profile(events, warmup=1)
  assert res["runs"] == 2 and res["run_us_median"] == 91.5
  assert res["ops_us_per_run"] == {"Conv": 40.0, "Concat": 6.0}
  (lv,) = res["conv_levels"]
  macs = 28 * 20 * 32 * 16 * 9  # 2.58 M multiply-adds per run
  assert lv == {"size": [28, 20], "nodes": 1, "macs": macs, "weights": 32 * 16 * 9, "us_per_run": 40.0,
                "gmacs_per_s": macs / 40e3}
  with pytest.raises(ValueError, match="3 runs"):
    summarize_profile(events, warmup=3)


def test_random_sparse_maps_hold_zero_in_their_holes_and_differ_in_hole_share():
  h, inv = random_sparse_maps(16)
  assert h.shape == inv.shape == (16, *GRID.shape) and h.dtype == np.float32
  assert (h[inv] == 0).all() and np.ptp(inv.mean(axis=(1, 2))) > 0.3


def test_random_inputs_give_one_map_or_a_batch_with_zero_cell_inputs_of_the_matching_shape():
  h, inv, cells = random_inputs(("cell_offset",))
  assert h.shape == inv.shape == GRID.shape and cells["cell_offset"].shape == (*GRID.shape, 2)
  h, inv, cells = random_inputs(("cell_offset",), 3)
  assert h.shape == (3, *GRID.shape) and cells["cell_offset"].shape == (3, *GRID.shape, 2)
  assert not cells["cell_offset"].any() and random_inputs((), 3)[2] == {}
  np.testing.assert_array_equal(h, random_sparse_maps(3)[0])

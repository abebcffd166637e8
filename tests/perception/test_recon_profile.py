"""Per-op and per-level profile of a reconstruction ONNX (omnistair.perception.recon_profile)."""

import numpy as np
import pytest
from onnx import TensorProto, helper, numpy_helper

from omnistair.grid import GRID
from omnistair.perception.recon_profile import conv_levels, random_inputs, random_sparse_maps, summarize_profile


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
  macs = 28 * 20 * 32 * 16 * 9  # 2.58 M multiply-adds per run
  graph = {(28, 20): {"nodes": 1, "macs": macs, "weights": 32 * 16 * 9}, (4, 3): {"nodes": 2, "macs": 7, "weights": 1}}
  res = summarize_profile(events, warmup=1, graph_levels=graph)
  assert res["runs"] == 2 and res["run_us_median"] == 91.5
  assert res["ops_us_per_run"] == {"Conv": 40.0, "Concat": 6.0}
  big, small = res["conv_levels"]
  assert big == {"size": [28, 20], "nodes": 1, "kernels": 1, "macs": macs, "weights": 32 * 16 * 9,
                 "us_per_run": 40.0, "gmacs_per_s": macs / 40e3}
  # a level of the graph the profile never timed is listed with no time and no rate
  assert small == {"size": [4, 3], "nodes": 2, "kernels": 0, "macs": 7, "weights": 1, "us_per_run": 0.0,
                   "gmacs_per_s": None}
  # without the graph the work is unknown; the profiled shapes (a kernel's SIMD-widened channels) never count
  (lv,) = summarize_profile(events, warmup=1)["conv_levels"]
  assert lv["kernels"] == 1 and lv["nodes"] is lv["macs"] is lv["weights"] is lv["gmacs_per_s"] is None
  with pytest.raises(ValueError, match="3 runs"):
    summarize_profile(events, warmup=3)


def _conv_graph(head_weight: str):
  # x [1, 3, 6, 4] -> 3 x 3 conv (5 outputs, padded) -> 2 x 2 stride-2 conv to a 1-channel head [1, 1, 3, 2]
  x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 3, 6, 4])
  y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 1, None, None])
  rng = np.random.default_rng(0)
  inits = [numpy_helper.from_array(rng.normal(size=(5, 3, 3, 3)).astype(np.float32), "wa"),
           numpy_helper.from_array(rng.normal(size=(1, 5, 2, 2)).astype(np.int8), "wq"),
           numpy_helper.from_array(np.float32(0.1), "s"), numpy_helper.from_array(np.int8(0), "z")]
  nodes = [helper.make_node("Conv", ["x", "wa"], ["a"], pads=[1, 1, 1, 1]),
           helper.make_node("DequantizeLinear", ["wq", "s", "z"], ["wb"]),
           helper.make_node("Conv", ["a", head_weight], ["y"], strides=[2, 2])]
  g = helper.make_graph(nodes, "g", [x], [y], inits)
  return helper.make_model(g, opset_imports=[helper.make_opsetid("", 18)])


def test_conv_levels_count_the_graphs_multiply_adds_per_output_size_by_hand():
  # 6 x 4 outputs of 5 x 3 x 3 x 3 weights; 3 x 2 outputs of 1 x 5 x 2 x 2 int8 weights (read through
  # their DequantizeLinear): the head counts 1 output channel, whatever width a CPU kernel gives it
  assert conv_levels(_conv_graph("wb")) == {(6, 4): {"nodes": 1, "macs": 24 * 135, "weights": 135},
                                            (3, 2): {"nodes": 1, "macs": 6 * 20, "weights": 20}}
  assert conv_levels(_conv_graph("not_an_initializer")) is None  # a weight the graph does not hold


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

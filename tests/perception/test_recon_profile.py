"""Per-op and per-level profile of a reconstruction ONNX (omnistair.perception.recon_profile)."""

import json

import numpy as np
import onnx
import pytest

from omnistair.cli.main import main
from omnistair.grid import GRID
from omnistair.perception.recon_onnx import SHIPPED_LIGHT_MODEL
from omnistair.perception.recon_profile import profile_recon, random_sparse_maps, summarize_profile
from omnistair.recon.padding import conv_macs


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


def test_the_light_model_profile_covers_all_its_convolutions_on_the_four_levels():
  res = profile_recon(SHIPPED_LIGHT_MODEL, runs=5, warmup=2)
  proto = onnx.load(str(SHIPPED_LIGHT_MODEL))
  levels = res["conv_levels"]
  assert [tuple(lv["size"]) for lv in levels] == [(28, 20), (14, 10), (7, 5), (4, 3)]
  assert sum(lv["nodes"] for lv in levels) == sum(n.op_type == "Conv" for n in proto.graph.node)
  # as onnxruntime runs them: its blocked kernels widen each 1-channel head (16 inputs) to 16 outputs
  assert sum(lv["macs"] for lv in levels) == conv_macs(proto) + 2 * 15 * 16 * GRID.nx * GRID.ny
  assert res["runs"] == 5 and res["ops_us_per_run"]["Conv"] > 0


def test_random_sparse_maps_hold_zero_in_their_holes_and_differ_in_hole_share():
  h, inv = random_sparse_maps(16)
  assert h.shape == inv.shape == (16, *GRID.shape) and h.dtype == np.float32
  assert (h[inv] == 0).all() and np.ptp(inv.mean(axis=(1, 2))) > 0.3


def test_recon_profile_cli_json_and_a_missing_file(capsys, tmp_path):
  assert main(["recon", "profile", "--onnx", str(SHIPPED_LIGHT_MODEL), "--runs", "3", "--warmup", "1",
               "--json"]) == 0
  doc = json.loads(capsys.readouterr().out)
  assert {"model", "runs", "run_us_median", "ops_us_per_run", "conv_levels"} <= doc.keys()
  assert main(["recon", "profile", "--onnx", str(tmp_path / "none.onnx")]) == 2
  assert "not found" in capsys.readouterr().err

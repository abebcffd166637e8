"""Where a reconstruction ONNX file spends its time: onnxruntime's own per-node profile, one thread.

The kernel time of every node is summed per op type and, for the convolutions, per output resolution
(28 x 20, 14 x 10, 7 x 5, 4 x 3), with the multiply-adds and weights of those convolutions as onnxruntime
runs them (its blocked kernels widen a 1-channel head to the SIMD block), so the rate
of each level shows whether it is bound by arithmetic or by streaming its weights (an int8 model's
convolutions give only their time: their weights are prepacked out of the profile). Profiling adds a
little time to every node; compare levels with each other, not with ``bench recon``'s latency.
"""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import numpy as np

from omnistair.grid import GRID
from omnistair.perception.local_map import zero_cell_inputs

CONV_OPS = ("Conv", "FusedConv", "QLinearConv")


def random_sparse_maps(frames: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
  """(height [F, NX, NY] m, invalid [F, NX, NY]) of random maps for checks and timing: each frame's share
  of holes drawn in [0, 1), N(0, 0.1 m) heights elsewhere."""
  rng = np.random.default_rng(seed)
  inv = rng.random((frames, *GRID.shape)) < rng.random((frames, 1, 1))
  return np.where(inv, 0.0, rng.normal(scale=0.1, size=inv.shape)).astype(np.float32), inv


def random_inputs(cell_inputs: tuple[str, ...], frames: int | None = None,
                  seed: int = 0) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
  """(height, invalid, cell inputs) to run a model taking ``cell_inputs`` on: :func:`random_sparse_maps`
  with all-zero cell inputs; one [NX, NY] map when ``frames`` is None, else [F, NX, NY]."""
  h, inv = random_sparse_maps(1 if frames is None else frames, seed)
  if frames is None:
    return h[0], inv[0], zero_cell_inputs(cell_inputs)
  return h, inv, zero_cell_inputs(cell_inputs, (frames,))


def _dims(shapes: list[dict]) -> list[list[int]]:
  return [next(iter(s.values())) for s in shapes]


def _conv_work(op: str, args: dict) -> tuple[tuple[int, int], int | None, int | None]:
  """(output H x W, multiply-adds, weights) of a conv node from its profiled shapes; an int8 QLinearConv
  runs NHWC with its weights prepacked (not in the profile), so only its size is known."""
  out = _dims(args["output_type_shape"])[0]
  if op == "QLinearConv":
    return (out[1], out[2]), None, None
  weight = _dims(args["input_type_shape"])[1]  # [O, I, kh, kw]
  return (out[2], out[3]), math.prod(out[1:]) * math.prod(weight[1:]), math.prod(weight)


def _add(a: int | None, b: int | None) -> int | None:
  return None if a is None or b is None else a + b


def summarize_profile(events: list[dict], warmup: int) -> dict:
  """Per-run op and conv-level totals of onnxruntime profile ``events``, the first ``warmup`` runs left out."""
  runs = sorted((e for e in events if e.get("name") == "model_run"), key=lambda e: e["ts"])
  if len(runs) <= warmup:
    raise ValueError(f"the profile holds {len(runs)} runs, not more than the {warmup} warm-up runs")
  start, n = runs[warmup]["ts"], len(runs) - warmup
  ops: dict[str, float] = {}
  levels: dict[tuple[int, int], dict] = {}
  for e in events:
    if e.get("cat") != "Node" or not e["name"].endswith("_kernel_time") or e["ts"] < start:
      continue
    op = e["args"]["op_name"]
    ops[op] = ops.get(op, 0.0) + e["dur"] / n
    if op in CONV_OPS:
      size, macs, weights = _conv_work(op, e["args"])
      lv = levels.setdefault(size, {"size": list(size), "nodes": 0, "macs": 0, "weights": 0, "us_per_run": 0.0})
      lv["us_per_run"] += e["dur"] / n
      lv["nodes"] += 1
      lv["macs"], lv["weights"] = _add(lv["macs"], macs), _add(lv["weights"], weights)
  for lv in levels.values():
    lv["nodes"], lv["macs"], lv["weights"] = (None if lv[k] is None else round(lv[k] / n)
                                              for k in ("nodes", "macs", "weights"))
    lv["gmacs_per_s"] = lv["macs"] / lv["us_per_run"] / 1e3 if lv["macs"] and lv["us_per_run"] > 0 else None
  return {"runs": n, "run_us_median": float(np.median([r["dur"] for r in runs[warmup:]])),
          "ops_us_per_run": dict(sorted(ops.items(), key=lambda kv: -kv[1])),
          "conv_levels": sorted(levels.values(), key=lambda lv: -lv["size"][0] * lv["size"][1])}


def profile_recon(path: str | Path | None = None, runs: int = 200, warmup: int = 20) -> dict:
  """Profile ``runs`` batch-1 runs of a reconstruction ONNX (default: the shipped one) on one thread."""
  from omnistair.perception.recon_onnx import ReconRunner

  with tempfile.TemporaryDirectory() as tmp:
    runner = ReconRunner(path, num_threads=1, profile_prefix=str(Path(tmp) / "ort"))
    h, inv, cells = random_inputs(runner.cell_inputs)
    for _ in range(runs + warmup):
      runner.run(h, inv, cells)
    events = json.loads(Path(runner.session.end_profiling()).read_text())
  return {"model": str(runner.path), **summarize_profile(events, warmup)}

"""Where a reconstruction ONNX file spends its time: onnxruntime's own per-node profile, one thread.

The kernel time of every node is summed per op type and, for the convolutions, per output resolution
(28 x 20, 14 x 10, 7 x 5, 4 x 3). Each level's convolutions, multiply-adds and weights are those of the
ONNX graph (:func:`conv_levels`), not of the shapes onnxruntime profiles: its blocked kernels widen
a channel count to their SIMD block (a 1-channel head to 8 outputs with AVX2, to 16 with AVX-512), so
the profiled shapes depend on the CPU and the graph's do not. The rate of each level (graph
multiply-adds per second) shows whether it is bound by arithmetic or by streaming its weights. Profiling
adds a little time to every node; compare levels with each other, not with ``bench recon``'s latency.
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


def conv_levels(proto) -> dict[tuple[int, int], dict] | None:
  """Per output size (H, W): the convolutions of one frame (batch 1) of an ONNX model, their multiply-adds
  and weights as the graph states them (zero channels included, an int8 model's weights read through
  their DequantizeLinear); None when a convolution's output size or weight is unknown (shapes are inferred
  first)."""
  import onnx

  proto = onnx.shape_inference.infer_shapes(proto)
  sizes = {}
  for v in list(proto.graph.value_info) + list(proto.graph.output):
    dims = v.type.tensor_type.shape.dim
    if len(dims) == 4 and all(d.HasField("dim_value") for d in dims[2:]):
      sizes[v.name] = (dims[2].dim_value, dims[3].dim_value)
  inits = {t.name: t for t in proto.graph.initializer}
  dequantized = {n.output[0]: n.input[0] for n in proto.graph.node if n.op_type == "DequantizeLinear"}
  levels: dict[tuple[int, int], dict] = {}
  for node in proto.graph.node:
    if node.op_type != "Conv":
      continue
    weight = dequantized.get(node.input[1], node.input[1])
    if node.output[0] not in sizes or weight not in inits:
      return None
    size, n_weights = sizes[node.output[0]], math.prod(inits[weight].dims)
    lv = levels.setdefault(size, {"nodes": 0, "macs": 0, "weights": 0})
    lv["nodes"] += 1
    lv["macs"] += size[0] * size[1] * n_weights
    lv["weights"] += n_weights
  return levels


def _conv_size(op: str, args: dict) -> tuple[int, int]:
  """Output H x W of a profiled conv node (an int8 QLinearConv runs NHWC, the float ones NCHW or NCHWc)."""
  out = next(iter(args["output_type_shape"][0].values()))
  return (out[1], out[2]) if op == "QLinearConv" else (out[2], out[3])


def summarize_profile(events: list[dict], warmup: int, graph_levels: dict[tuple[int, int], dict] | None = None) -> dict:
  """Per-run op and conv-level totals of onnxruntime profile ``events``, the first ``warmup`` runs left out;
  each level's nodes, multiply-adds and weights come from ``graph_levels`` (:func:`conv_levels`; None
  where unknown), its ``kernels`` (conv kernels run per run) and time from the profile."""
  runs = sorted((e for e in events if e.get("name") == "model_run"), key=lambda e: e["ts"])
  if len(runs) <= warmup:
    raise ValueError(f"the profile holds {len(runs)} runs, not more than the {warmup} warm-up runs")
  start, n = runs[warmup]["ts"], len(runs) - warmup
  ops: dict[str, float] = {}
  timed: dict[tuple[int, int], list[float]] = {}  # size -> [kernels, us] summed over the runs
  for e in events:
    if e.get("cat") != "Node" or not e["name"].endswith("_kernel_time") or e["ts"] < start:
      continue
    op = e["args"]["op_name"]
    ops[op] = ops.get(op, 0.0) + e["dur"] / n
    if op in CONV_OPS:
      t = timed.setdefault(_conv_size(op, e["args"]), [0, 0.0])
      t[0], t[1] = t[0] + 1, t[1] + e["dur"]
  graph_levels = graph_levels or {}
  levels = []
  for size in set(timed) | set(graph_levels):
    work = graph_levels.get(size, {})
    kernels, us = timed.get(size, (0, 0.0))
    macs = work.get("macs")
    levels.append({"size": list(size), "nodes": work.get("nodes"), "kernels": round(kernels / n),
                   "macs": macs, "weights": work.get("weights"), "us_per_run": us / n,
                   "gmacs_per_s": macs / (us / n) / 1e3 if macs and us > 0 else None})
  return {"runs": n, "run_us_median": float(np.median([r["dur"] for r in runs[warmup:]])),
          "ops_us_per_run": dict(sorted(ops.items(), key=lambda kv: -kv[1])),
          "conv_levels": sorted(levels, key=lambda lv: -lv["size"][0] * lv["size"][1])}


def profile_recon(path: str | Path | None = None, runs: int = 200, warmup: int = 20) -> dict:
  """Profile ``runs`` batch-1 runs of a reconstruction ONNX (default: the shipped one) on one thread."""
  import onnx

  from omnistair.perception.recon_onnx import ReconRunner

  with tempfile.TemporaryDirectory() as tmp:
    runner = ReconRunner(path, num_threads=1, profile_prefix=str(Path(tmp) / "ort"))
    h, inv, cells = random_inputs(runner.cell_inputs)
    for _ in range(runs + warmup):
      runner.run(h, inv, cells)
    events = json.loads(Path(runner.session.end_profiling()).read_text())
  return {"model": str(runner.path), **summarize_profile(events, warmup, conv_levels(onnx.load(str(runner.path))))}

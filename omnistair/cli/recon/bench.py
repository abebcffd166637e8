"""`omnistair bench recon`: batch-1 latency of the reconstruction ONNX files on one thread and on all."""

from __future__ import annotations

import sys
import time

from omnistair.cli.output import dumps

TARGET_LATENCY_MS = 2.0
"""The paper's onboard figure (2 ms on an Orin NX GPU), asked of one CPU core here."""


def latency_ms(runner, iters: int, warmup: int) -> dict[str, float]:
  """{median, p99} of ``iters`` timed runs of ``runner`` on one random sparse map, after ``warmup``."""
  import numpy as np

  from omnistair.perception.recon_profile import random_inputs

  h, inv, cells = random_inputs(runner.cell_inputs)
  for _ in range(warmup):
    runner.run(h, inv, cells)
  ts = np.empty(iters)
  for k in range(iters):
    t0 = time.perf_counter()
    runner.run(h, inv, cells)
    ts[k] = time.perf_counter() - t0
  return {"median": float(np.median(ts) * 1e3), "p99": float(np.percentile(ts, 99) * 1e3)}


def bench_model(path: str | None, iters: int = 500, warmup: int = 50) -> dict:
  """Latency of one ONNX file on one thread and on all threads, its parameters and convolution work."""
  import os

  import onnx

  from omnistair.perception.recon_onnx import ReconRunner
  from omnistair.recon.padding import PADDING_KEY, conv_macs

  one = ReconRunner(path, num_threads=1)
  a = latency_ms(one, iters, warmup)
  b = latency_ms(ReconRunner(path, num_threads=0), iters, warmup)
  macs = conv_macs(onnx.load(str(one.path)))
  return {"model": str(one.path), "params": one.params, "providers": one.providers, "cpu_count": os.cpu_count(),
          "channel_multiple": int(one.metadata.get(PADDING_KEY, 1)), "conv_macs": macs,
          "gmacs_per_s_1thread": None if macs is None else macs / a["median"] / 1e6,
          "latency_ms_median_1thread": a["median"], "latency_ms_p99_1thread": a["p99"],
          "latency_ms_median_allthreads": b["median"], "latency_ms_p99_allthreads": b["p99"],
          "target_ms": TARGET_LATENCY_MS, "meets_target_1thread": a["median"] <= TARGET_LATENCY_MS,
          "over_target_ms_1thread": max(0.0, a["median"] - TARGET_LATENCY_MS)}


def describe(r: dict) -> str:
  """One line of the text output: a file's size, work and latency against the target."""
  work = "" if r["conv_macs"] is None else (
    f"{r['conv_macs'] / 1e6:.1f} M conv multiply-adds (channels padded to {r['channel_multiple']}), "
    f"{r['gmacs_per_s_1thread']:.1f} G/s on 1 thread; ")
  met = "met" if r["meets_target_1thread"] else f"missed by {r['over_target_ms_1thread']:.3f} ms"
  return (f"{r['model']}: {r['params']} params; {work}batch 1: "
          f"1 thread median {r['latency_ms_median_1thread']:.3f} ms p99 {r['latency_ms_p99_1thread']:.3f} ms; "
          f"all threads median {r['latency_ms_median_allthreads']:.3f} ms "
          f"p99 {r['latency_ms_p99_allthreads']:.3f} ms; target {r['target_ms']} ms on one core: {met}")


def bench(onnx: str | None = None, light: bool = True, iters: int = 500, warmup: int = 50, json: bool = False) -> int:
  """Batch-1 latency (median, p99) of the reconstruction ONNX on one thread and on all threads.

  Args:
    onnx: ONNX file (default: the shipped omnistair/assets/egau.onnx).
    light: also time the shipped variants, light (egau_light.onnx) and int8 (egau_int8.onnx), when present.
    iters: timed runs per setting.
    warmup: untimed runs first.
    json: print JSON.
  """
  from omnistair.machine import machine_info, machine_label
  from omnistair.perception.recon_onnx import SHIPPED_INT8_MODEL, SHIPPED_LIGHT_MODEL

  res = bench_model(onnx, iters, warmup)
  res["machine"] = machine_info(1)  # figures on 1 thread; *_allthreads on machine.logical_cores
  label = machine_label(res["machine"])
  variants = [("light", SHIPPED_LIGHT_MODEL), ("int8", SHIPPED_INT8_MODEL)]
  for key, path in variants:
    if light and onnx is None and path.exists():
      res[key] = bench_model(str(path), iters, warmup)
  if json:
    print(f"bench recon: {label}", file=sys.stderr)
    print(dumps(res, indent=1))
  else:
    print(f"machine: {label}")
    for r in [res] + [res[k] for k, _ in variants if k in res]:
      print(describe(r))
  return 0

"""`omnistair recon profile`: where a reconstruction ONNX spends its time on one thread."""

from __future__ import annotations

from omnistair.cli.output import dumps
from omnistair.cli.recon.common import values_are_user_errors


def profile(onnx: str | None = None, runs: int = 200, warmup: int = 20, json: bool = False) -> int:
  """Where a reconstruction ONNX spends its time on one thread (onnxruntime's per-node profile): time per
  op type, and per resolution level the convolutions' multiply-adds, weights, time and rate.

  Args:
    onnx: ONNX file (default: the shipped omnistair/assets/egau.onnx).
    runs: profiled runs (batch 1).
    warmup: runs left out first.
    json: print JSON.
  """
  from omnistair.perception.recon_profile import profile_recon

  with values_are_user_errors():
    res = profile_recon(onnx, runs, warmup)
  if json:
    print(dumps(res, indent=1))
    return 0
  print(f"{res['model']}: {res['runs']} runs on 1 thread, median {res['run_us_median']:.0f} us with profiling")
  for lv in res["conv_levels"]:
    work = "" if lv["macs"] is None else (f"{lv['macs'] / 1e6:.1f} M multiply-adds, "
                                          f"{lv['weights'] / 1e3:.0f} k weights, {lv['gmacs_per_s']:.1f} G/s, ")
    print(f"  convs at {lv['size'][0]} x {lv['size'][1]}: {lv['nodes']} nodes, {work}{lv['us_per_run']:.0f} us")
  print("  per op type (us per run): " + ", ".join(f"{k} {v:.0f}" for k, v in res["ops_us_per_run"].items()))
  return 0

"""`omnistair` command line: `omnistair GROUP [COMMAND] [--flags]`.

Each command is a plain function whose signature tyro turns into flags; modules are imported
only when their command runs, so `omnistair bench mapping` never imports torch or mjlab.
"""

from __future__ import annotations

import importlib
import sys

COMMANDS: dict[str, tuple[str, str]] = {
  "demo": ("omnistair.cli.demo:main", "the main job: stair course, Mid-360, rolling map, figures"),
  "eval mapping": ("omnistair.cli.eval_mapping:main", "rolling map vs probabilistic baseline per direction"),
  "record": ("omnistair.cli.replay:record", "write a simulated run as a ROS 2 bag (PointCloud2 + Odometry)"),
  "replay": ("omnistair.cli.replay:main", "replay a ROS 2 bag through the rolling map and EGAU"),
  "bench lidar": ("omnistair.cli.bench:lidar", "Mid-360 simulation throughput per frame"),
  "bench mapping": ("omnistair.cli.bench:mapping", "fusion and extraction time, rolling map vs baseline"),
  "bench soak": ("omnistair.cli.bench:soak", "long run in simulated time: memory and latency drift"),
  "bench recon": ("omnistair.cli.recon:bench", "EGAU ONNX latency at batch 1"),
  "bench loco": ("omnistair.cli.loco:bench", "env-steps/s of the stair task vs mjlab's stock task"),
  "data generate": ("omnistair.cli.data:generate", "EGAU training data from the real pipeline"),
  "recon train": ("omnistair.cli.recon:train", "train EGAU or the baseline"),
  "recon eval": ("omnistair.cli.recon:evaluate", "Table II metrics of a checkpoint and references"),
  "recon export": ("omnistair.cli.recon:export", "single-file ONNX export"),
  "recon pad": ("omnistair.cli.recon:pad", "pad an ONNX model's channels for onnxruntime's fast x86 kernels"),
  "recon profile": ("omnistair.cli.recon:profile", "per-op and per-resolution time of an ONNX model, one thread"),
  "recon quantize": ("omnistair.cli.recon:quantize", "int8 copy of an ONNX model, calibrated on training frames"),
  "recon ablation": ("omnistair.cli.recon:ablation", "the five rows of Table II"),
  "recon compare": ("omnistair.cli.recon:compare", "paired terrain bootstrap of models' Table II metrics"),
  "recon curves": ("omnistair.cli.recon:curves", "validation curves of training runs side by side"),
  "recon cells": ("omnistair.cli.recon:cells", "how well each cell input marks edge cells read on the wrong tread"),
  "loco train": ("omnistair.cli.loco:train", "PPO training of a stair task"),
  "loco eval": ("omnistair.cli.loco:evaluate", "safe stepping rate and velocity tracking"),
  "loco export": ("omnistair.cli.loco:export", "ONNX export of a policy"),
}


def _usage() -> str:
  lines = ["usage: omnistair COMMAND [--help] [flags]", "", "commands:"]
  for name, (_, doc) in COMMANDS.items():
    lines.append(f"  {name:<16} {doc}")
  return "\n".join(lines)


def resolve(argv: list[str]) -> tuple[str, list[str]]:
  """Longest command name matching the start of argv, and the remaining flags."""
  for n in (2, 1):
    name = " ".join(argv[:n])
    if len(argv) >= n and name in COMMANDS:
      return name, argv[n:]
  raise KeyError(" ".join(argv[:2]))


def main(argv: list[str] | None = None) -> int:
  argv = list(sys.argv[1:] if argv is None else argv)
  if not argv or argv[0] in ("-h", "--help"):
    print(_usage())
    return 0
  try:
    name, rest = resolve(argv)
  except KeyError:
    print(f"omnistair: unknown command {' '.join(argv[:2])!r}\n\n{_usage()}", file=sys.stderr)
    return 2
  import tyro

  module, func = COMMANDS[name][0].split(":")
  fn = getattr(importlib.import_module(module), func)
  from omnistair.errors import InputFileError

  try:
    result = tyro.cli(fn, args=rest, prog=f"omnistair {name}")
  except InputFileError as e:
    print(f"omnistair {name}: error: {e}", file=sys.stderr)
    return 2
  return int(result) if isinstance(result, int) else 0


if __name__ == "__main__":
  sys.exit(main())

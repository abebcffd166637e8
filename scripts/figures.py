#!/usr/bin/env python
"""Regenerate the figures of docs/img from the shipped EGAU model (``make figures``).

* ``phase_05_lateral_ascent.png``, ``timeline.png``: ``omnistair demo`` (the README's figures);
* ``recon_stairs_up.png``, ``recon_stairs_down.png``: ``omnistair recon eval --figures`` on the test
  split of ``recon_w1`` (docs/recon.md), ``recon_w8_stairs_down.png`` on that of ``recon_w8``. Only
  the test split is generated (``data generate --splits test``: the same terrains and frames as in
  the full 24000-frame datasets), under ``build/figures/``.

Every figure records the model's file name and SHA-256 (PNG text ``omnistair:model`` and
``omnistair:model_sha256``) and the machine (``omnistair:machine``); ``tests/test_figures.py``
checks them against ``omnistair/assets/egau.onnx``.

  scripts/figures.py [--only demo|recon] [--work build/figures]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IMG = ROOT / "docs" / "img"

DATASETS = {"recon_w1": ("--warmup", "2.5"), "recon_w8": ("--warmup", "8")}
"""The datasets of docs/recon.md's figures: ``data generate --frames 24000 --seed 0`` with these flags."""

FIGURES = {
  "phase_05_lateral_ascent.png": ("demo", "phase_05_lateral_ascent.png"),
  "timeline.png": ("demo", "timeline.png"),
  "recon_stairs_up.png": ("recon_w1", "recon_stairs_up.png"),
  "recon_stairs_down.png": ("recon_w1", "recon_stairs_down.png"),
  "recon_w8_stairs_down.png": ("recon_w8", "recon_stairs_down.png"),
}
"""docs/img file -> (source run, file the run writes)."""


def _omnistair(*args: str) -> None:
  print("+ omnistair " + " ".join(args), file=sys.stderr, flush=True)
  subprocess.run([sys.executable, "-m", "omnistair.cli.main", *args], check=True, cwd=ROOT)


def main() -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--only", choices=("demo", "recon"), default=None)
  ap.add_argument("--work", type=Path, default=ROOT / "build" / "figures")
  a = ap.parse_args()

  from omnistair import viz
  from omnistair.machine import machine_info, machine_label
  from omnistair.perception.recon_onnx import SHIPPED_MODEL

  runs: dict[str, Path] = {}
  if a.only in (None, "demo"):
    runs["demo"] = a.work / "demo"
    _omnistair("demo", "--out", str(runs["demo"]))  # writes the model's hash into its figures
  if a.only in (None, "recon"):
    from omnistair.recon.evaluate import onnx_predictor, save_figures

    predictor, _ = onnx_predictor(SHIPPED_MODEL)
    meta = {**viz.model_metadata(SHIPPED_MODEL), viz.MACHINE_KEY: machine_label(machine_info())}
    for name, flags in DATASETS.items():
      data = a.work / name
      if not (data / "meta.json").exists():
        _omnistair("data", "generate", "--out", str(data), "--frames", "24000", "--seed", "0", "--workers", "2",
                   *flags, "--splits", "test")
      runs[name] = a.work / f"{name}_figures"
      for p in save_figures(predictor, str(data), runs[name], split="test"):
        viz.stamp_png(p, meta)  # save_figures writes none: the model that just ran, recorded here
  IMG.mkdir(parents=True, exist_ok=True)
  for dest, (run, src) in FIGURES.items():
    if run in runs:
      shutil.copyfile(runs[run] / src, IMG / dest)
      print(f"docs/img/{dest} <- {runs[run] / src}", file=sys.stderr)
  return 0


if __name__ == "__main__":
  sys.exit(main())

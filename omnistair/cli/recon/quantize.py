"""`omnistair recon quantize`: an int8 copy of a reconstruction ONNX, calibrated on training frames."""

from __future__ import annotations

from pathlib import Path

from omnistair.cli.output import dumps
from omnistair.cli.recon.common import values_are_user_errors


def quantize(data: str, onnx: str = "omnistair/assets/egau.onnx", out: str = "omnistair/assets/egau_int8.onnx",
             frames: int = 256, seed: int = 0, check_frames: int = 512) -> int:
  """Int8 (static QDQ) copy of a reconstruction ONNX, calibrated on training frames; prints its size and
  its difference from the float model on test frames.

  Args:
    data: dataset directory (or several, comma-separated); calibration frames come from the train split.
    onnx: float ONNX file to quantize.
    out: int8 ONNX file to write.
    frames: calibration frames (drawn at random with --seed).
    seed: seed of the calibration draw.
    check_frames: test-split frames on which the int8 and float outputs are compared.
  """
  import numpy as np

  from omnistair.perception.recon_onnx import ReconRunner
  from omnistair.recon.dataset import load_splits
  from omnistair.recon.quantize import quantize_onnx

  with values_are_user_errors():
    info = quantize_onnx(onnx, out, load_splits(data, "train"), frames=frames, seed=seed, data=data)
  print(f"wrote {out} ({Path(out).stat().st_size / 1e6:.2f} MB; {len(info['float_nodes'])} full-resolution convs, "
        f"pools and concats kept float; calibrated on {info['calibration']['frames']} train frames)")
  fr = load_splits(data, "test", check_frames)
  if len(fr):
    c = fr.cell_inputs()
    a, b = ReconRunner(onnx).run(fr.raw, fr.invalid, c), ReconRunner(out).run(fr.raw, fr.invalid, c)
    d = np.abs(a.height - b.height)
    print(dumps({"frames": len(fr), "mean_abs_height_diff_m": float(d.mean()), "max_abs_height_diff_m": float(d.max()),
                 "max_abs_edge_prob_diff": float(np.abs(a.edge_prob - b.edge_prob).max())}))
  return 0

"""`omnistair recon export`: a checkpoint as one ONNX file with its metadata."""

from __future__ import annotations

from pathlib import Path

from omnistair.cli.output import dumps
from omnistair.cli.recon.common import values_are_user_errors


def export(checkpoint: str, out: str = "omnistair/assets/egau.onnx", opset: int = 18,
           check_data: str | None = None, channel_multiple: int = 16) -> int:
  """Export a checkpoint to a single-file ONNX with metadata; optionally check parity on real frames.

  Args:
    checkpoint: torch checkpoint (last.pt, or last.pt#ema for its weight average).
    out: ONNX file to write.
    opset: ONNX opset.
    check_data: dataset directory: compare torch and onnxruntime on its test split (max |dh| in m).
    channel_multiple: zero-pad the hidden channels to this multiple (16: AVX-512's block, also AVX2's
      8 x 2) so onnxruntime runs every convolution in its blocked x86 kernels; same outputs. 1: off.
  """
  from omnistair.recon.export import export_onnx

  with values_are_user_errors():
    meta = export_onnx(checkpoint, out, opset, channel_multiple)
  print(f"wrote {out} ({Path(out).stat().st_size / 1e6:.2f} MB, {meta['omnistair.params']} params)")
  if check_data:
    print(dumps(parity_on(check_data, checkpoint, out)))
  return 0


def parity_on(data: str, checkpoint: str, onnx: str, frames: int = 512) -> dict:
  """{frames, max_abs_height_m, max_abs_edge_prob}: torch against onnxruntime on the first ``frames``
  test frames of ``data``."""
  import numpy as np

  from omnistair.perception.recon_onnx import ReconRunner
  from omnistair.recon.checkpoint import load_checkpoint
  from omnistair.recon.dataset import load_split
  from omnistair.recon.evaluate import predict

  fr = load_split(data, "test", frames)
  model, _ = load_checkpoint(checkpoint)
  th, te = predict(model, fr.raw, fr.invalid, fr.cell_inputs())
  r = ReconRunner(onnx).run(fr.raw, fr.invalid, fr.cell_inputs())
  return {"frames": len(fr), "max_abs_height_m": float(np.abs(th - r.height).max()),
          "max_abs_edge_prob": float(np.abs(te - r.edge_prob).max())}

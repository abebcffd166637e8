"""`omnistair recon pad`: a float reconstruction ONNX with its hidden channels zero-padded to the SIMD block."""

from __future__ import annotations

from omnistair.cli.output import dumps
from omnistair.cli.recon.common import values_are_user_errors


def pad(onnx: str, out: str | None = None, multiple: int = 16, check_frames: int = 64) -> int:
  """Zero-pad the hidden channels of a float reconstruction ONNX (one exported with
  --channel-multiple 1) to a multiple of the x86 SIMD block, and give its Resizes constant scales (the
  shape arithmetic they read dropped); prints what changed and the largest output difference on random
  maps.

  Args:
    onnx: float ONNX file.
    out: file to write (default: overwrite --onnx).
    multiple: channel multiple (16 for AVX-512 and AVX2).
    check_frames: random sparse maps on which the padded and the original outputs are compared.
  """
  import numpy as np
  import onnx as onnx_lib

  from omnistair.perception.recon_onnx import ReconRunner
  from omnistair.perception.recon_profile import random_inputs
  from omnistair.recon.padding import pad_for_cpu, save_onnx

  out = out or onnx
  with values_are_user_errors():
    src = ReconRunner(onnx)  # validates the file: exists, omnistair model, our grid
    proto, counts = pad_for_cpu(onnx_lib.load(onnx), multiple)
  save_onnx(proto, out)
  h, inv, cells = random_inputs(src.cell_inputs, check_frames)
  a, b = src.run(h, inv, cells), ReconRunner(out).run(h, inv, cells)
  print(f"wrote {out}: {counts['convs_widened']} convs widened to a multiple of {multiple}, "
        f"{counts['resizes_with_scales']} resizes given constant scales, "
        f"{counts['nodes_dropped']} unused nodes dropped")
  print(dumps({"frames": check_frames, "max_abs_height_diff_m": float(np.abs(a.height - b.height).max()),
               "max_abs_edge_prob_diff": float(np.abs(a.edge_prob - b.edge_prob).max())}))
  return 0

"""Int8 post-training quantization of a reconstruction ONNX file (onnxruntime static QDQ).

Weights are int8 per output channel, activations uint8 with percentile calibration on frames of
a dataset's ``train`` split (the runtime's own inputs). The convolutions at the full 28 x 20
resolution (the first encoder layer, the last decoder level of both streams and the two heads)
stay float: quantising them roughens the flat ground, and they are cheap (at most 26 channels;
docs/recon.md gives the measured trade-off). So do the channel concats at full resolution, the
first of which stacks the network's input: 8 bits would round the input heights to millimetres
(quantised, the int8 model's mean difference from the float one is three times larger). The
output uses only standard ONNX ops (QuantizeLinear / DequantizeLinear around float Conv), so
:class:`ReconRunner` runs it as any other model, and its metadata keeps the source's entries plus
``omnistair.quantization``.
"""

from __future__ import annotations

import contextlib
import io
import json
import tempfile
from pathlib import Path

import numpy as np

from omnistair.grid import GRID
from omnistair.perception.recon_onnx import INPUT_NAMES, ReconModelError, ReconRunner
from omnistair.recon.dataset import FrameArrays
from omnistair.recon.padding import save_onnx

QUANT_KEY = "omnistair.quantization"


def full_resolution_nodes(model) -> list[str]:
  """Names of the Conv, MaxPool and Concat nodes of an ONNX model (shapes inferred) whose output is
  [B, C, NX, NY]: the convolutions at full resolution, the concats that feed them (among them the input
  stack), and the 3 x 3 pools of the off-centre rule (``models.off_centre_cells``), whose inputs hold a
  large stand-in for infinity that 8 bits cannot keep."""
  vi = {v.name: v for v in list(model.graph.value_info) + list(model.graph.output)}
  names = []
  for node in model.graph.node:
    if node.op_type not in ("Conv", "MaxPool", "Concat"):
      continue
    t = vi.get(node.output[0])
    dims = [d.dim_value for d in t.type.tensor_type.shape.dim] if t is not None else []
    if len(dims) == 4 and tuple(dims[2:]) == GRID.shape:
      names.append(node.name)
  return names


class _Frames:
  """onnxruntime CalibrationDataReader over single frames (batch 1, as the runtime)."""

  def __init__(self, fr: FrameArrays, idx: np.ndarray, cell_inputs: tuple[str, ...] = ()):
    cells = fr.cell_inputs()
    missing = [c for c in cell_inputs if c not in cells]
    if missing:
      raise ValueError(f"the model takes cell inputs {missing} that the calibration data lacks")
    self._it = iter([{INPUT_NAMES[0]: fr.raw[i:i + 1].astype(np.float32), INPUT_NAMES[1]: fr.invalid[i:i + 1],
                      **{c: cells[c][i:i + 1].astype(np.float32) for c in cell_inputs}} for i in idx])

  def get_next(self):
    return next(self._it, None)


def quantize_onnx(src: str | Path, out: str | Path, calib: FrameArrays, frames: int = 256, seed: int = 0,
                  data: str | None = None) -> dict:
  """Write the int8 model of ``src`` to ``out`` calibrated on ``frames`` random frames of ``calib``;
  returns the ``omnistair.quantization`` metadata."""
  import onnx
  from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
  from onnxruntime.quantization.shape_inference import quant_pre_process

  runner = ReconRunner(src)  # validates the file: exists, omnistair model, our grid
  if runner.metadata.get(QUANT_KEY):
    raise ReconModelError(f"{src}: already quantized")
  if len(calib) == 0 or frames < 1:
    raise ValueError("quantization needs at least one calibration frame")
  idx = np.sort(np.random.default_rng(seed).choice(len(calib), size=min(frames, len(calib)), replace=False))
  out = Path(out)
  out.parent.mkdir(parents=True, exist_ok=True)
  with tempfile.TemporaryDirectory() as tmp:
    pre = Path(tmp) / "pre.onnx"
    # ONNX shape inference only (portable ops; the symbolic pass cannot size a Resize given scales)
    quant_pre_process(str(src), str(pre), skip_optimization=True, skip_symbolic_shape=True)
    keep_float = full_resolution_nodes(onnx.load(str(pre)))
    q = Path(tmp) / "q.onnx"
    with contextlib.redirect_stdout(io.StringIO()):  # the calibrator prints its progress
      quantize_static(str(pre), str(q), _Frames(calib, idx, runner.cell_inputs), quant_format=QuantFormat.QDQ,
                      per_channel=True,
                      activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                      op_types_to_quantize=["Conv", "Relu", "MaxPool", "Concat", "Resize"],
                      nodes_to_exclude=keep_float, calibrate_method=CalibrationMethod.Percentile)
    proto = onnx.load(str(q))
  info = {"scheme": "onnxruntime static QDQ: int8 per-channel weights, uint8 activations, percentile calibration",
          "source": Path(src).name, "calibration": {"data": data, "split": "train", "frames": int(len(idx)),
                                                     "seed": int(seed)},
          "float_nodes": keep_float}
  entry = proto.metadata_props.add()
  entry.key, entry.value = QUANT_KEY, json.dumps(info)
  save_onnx(proto, out)
  return info

"""Single-file ONNX export of a reconstruction checkpoint (run by :mod:`omnistair.perception.recon_onnx`)."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import torch
from torch import nn

from omnistair import __version__
from omnistair.grid import GRID
from omnistair.perception.local_map import CELL_ARRAYS, zero_cell_inputs
from omnistair.perception.recon_onnx import INPUT_NAMES, ONNX_FORMAT, OUTPUT_NAMES
from omnistair.recon.models import count_parameters
from omnistair.recon.padding import PADDING_KEY, pad_for_cpu, save_onnx, simplify_resizes
from omnistair.recon.checkpoint import load_checkpoint


class ExportWrapper(nn.Module):
  """(height, invalid bool, *cell inputs in ``cfg.runtime_inputs`` order) -> (height, edge probability)."""

  def __init__(self, model: nn.Module):
    super().__init__()
    self.model = model

  def forward(self, height: torch.Tensor, invalid: torch.Tensor,
              *cells: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    h, logit = self.model(height, invalid, dict(zip(self.model.cfg.runtime_inputs, cells)))
    return h, torch.sigmoid(logit)


def _cell_input_doc(name: str) -> str:
  """One cell input of the ONNX file, for its metadata: name, dtype, shape, what it holds."""
  a = CELL_ARRAYS[name]
  return f"; {name} float32 [B,28,20{''.join(f',{d}' for d in a.shape)}] (LocalMap.info: {a.holds}; {a.unmeasured})"


def relative_paths(paths: str, root: Path | None = None) -> str:
  """Comma-separated ``paths`` with each one under ``root`` (default: the working directory) relative
  to it, the others as given: a file's metadata says what it was trained on without the machine's
  directory layout."""
  root = (root or Path.cwd()).resolve()
  out = []
  for p in paths.split(","):
    q = Path(p.strip())
    inside = q.is_absolute() and q.resolve().is_relative_to(root)
    out.append(str(q.resolve().relative_to(root)) if inside else p.strip())
  return ",".join(out)


def training_metadata(ck: dict) -> dict:
  """The training config a checkpoint records (dataset and run paths relative, :func:`relative_paths`),
  with the steps done, training frames and wall time."""
  tc = {"net": ck.get("net_config"), "loss": ck.get("loss_config"), **ck.get("train_config", {})}
  for k in ("data", "out"):
    if isinstance(tc.get(k), str):
      tc[k] = relative_paths(tc[k])
  return tc | {"steps_done": ck.get("step"), "train_frames": ck.get("train_frames"), "wall_s": ck.get("wall_s")}


def onnx_metadata(model: nn.Module, ck: dict) -> dict[str, str]:
  net = ck["net_config"]
  return {
    "omnistair.format": ONNX_FORMAT,
    "omnistair.version": __version__,
    "omnistair.grid": json.dumps({"nx": GRID.nx, "ny": GRID.ny, "resolution": GRID.resolution,
                                  "x_min": GRID.x_min, "y_min": GRID.y_min}),
    "omnistair.grid_convention": "map[i, j], i along +x (forward) from x=-0.7, j along +y (left) from y=-0.5, "
                                 "0.05 m cells, foot frame F, metres above the support surface",
    "omnistair.normalization": json.dumps({
      "height_input": "valid * height / height_scale", "invalid_input": "invalid as 0/1",
      "height_output": ("valid * height + height_scale * net" if net["residual_input"] else "height_scale * net"),
      "height_scale": net["height_scale"], "residual_input": net["residual_input"]}),
    "omnistair.inputs": "sparse_height float32 [B,28,20] m (0 where invalid); invalid bool [B,28,20]"
                        + "".join(_cell_input_doc(c) for c in model.cfg.runtime_inputs),
    "omnistair.outputs": "height float32 [B,28,20] m; edge_prob float32 [B,28,20] (sigmoid of the edge logit)",
    "omnistair.net_config": json.dumps(net),
    "omnistair.params": str(count_parameters(model)),
    "omnistair.training": json.dumps(training_metadata(ck)),
  }


def export_onnx(checkpoint: str | Path, out: str | Path, opset: int = 18, channel_multiple: int = 16) -> dict:
  """Write ``out`` (one file, weights embedded); returns its metadata. With ``channel_multiple`` > 1
  the hidden channels are zero-padded to that multiple (:func:`~omnistair.recon.padding.pad_for_cpu`:
  same outputs, onnxruntime's blocked x86 kernels; 1 keeps the trained widths); either way its Resizes
  get constant scales (:func:`~omnistair.recon.padding.simplify_resizes`)."""
  import onnx

  model, ck = load_checkpoint(checkpoint)
  wrapper = ExportWrapper(model).eval()
  cells = model.cfg.runtime_inputs
  example = (torch.zeros(1, *GRID.shape), torch.zeros(1, *GRID.shape, dtype=torch.bool),
             *(torch.from_numpy(v) for v in zero_cell_inputs(cells, (1,)).values()))
  batch = torch.export.Dim("batch", min=1, max=65536)
  out = Path(out)
  out.parent.mkdir(parents=True, exist_ok=True)
  with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    prog = torch.onnx.export(wrapper, example, dynamo=True, external_data=False, opset_version=opset,
                             input_names=list(INPUT_NAMES + cells), output_names=list(OUTPUT_NAMES),
                             dynamic_shapes=({0: batch}, {0: batch})
                             + ((tuple({0: batch} for _ in cells),) if cells else ()),
                             verbose=False)
  proto = prog.model_proto
  meta = onnx_metadata(model, ck)
  del proto.metadata_props[:]
  for k, v in meta.items():
    entry = proto.metadata_props.add()
    entry.key, entry.value = k, v
  onnx.checker.check_model(proto)
  if channel_multiple > 1:
    proto, _ = pad_for_cpu(proto, channel_multiple)
    meta[PADDING_KEY] = str(channel_multiple)
  else:
    simplify_resizes(proto)
  save_onnx(proto, out)
  return meta

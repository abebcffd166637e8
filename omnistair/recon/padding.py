"""Zero-pad the channels of an exported reconstruction network to a multiple of the CPU's SIMD block.

onnxruntime's x86 CPU provider runs a convolution in its blocked NCHWc layout only when the channel
counts are multiples of the block (8 floats with AVX2, 16 with AVX-512); the paper-sized EGAU's widths
(26, 52, 104, 208 and half of those in the edge stream) mostly are not, and those convolutions fall back
to im2col + GEMM. Padding every hidden convolution's output with zero filters (zero weights, zero bias,
so the ReLU keeps the extra channels at 0) and giving the next convolutions zero weights on them leaves
the network's function unchanged while every convolution gets the blocked kernels.

The pass works on the ONNX file itself (BatchNorm already folded into the convolutions by the
export), so it applies to a shipped model without its checkpoint. Tensors between convolutions may
pass through Relu, MaxPool, Resize (whose output size takes its channel count from its input) and
channel Concats; a convolution whose output reaches anything else (a head, a graph output) keeps its
width.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from omnistair.perception.recon_profile import conv_levels

PASS_THROUGH = ("Relu", "MaxPool", "Resize")
"""Ops that keep the channel layout of their first input."""

PADDING_KEY = "omnistair.channel_multiple"
"""ONNX metadata key: the multiple the hidden channels were padded to (absent: not padded)."""


def save_onnx(proto, out) -> None:
  """Write ``proto`` to ``out`` as one file (weights embedded), through a temporary file so a reader
  never sees half of it."""
  import onnx

  tmp = Path(out).with_suffix(".tmp")
  onnx.save_model(proto, str(tmp), save_as_external_data=False)
  tmp.replace(out)


def _attr(node, name: str, default=None):
  import onnx

  for a in node.attribute:
    if a.name == name:
      return onnx.helper.get_attribute_value(a)
  return default


def _consumers(graph) -> dict[str, list]:
  out: dict[str, list] = {}
  for node in graph.node:
    for k, name in enumerate(node.input):
      out.setdefault(name, []).append((node, k))
  return out


def _feeds_convs_only(name: str, consumers: dict, graph_outputs: set[str]) -> bool:
  """Whether every use of tensor ``name``, followed through pass-through ops and channel concats, is a
  convolution's data input or a Shape."""
  if name in graph_outputs:
    return False
  for node, k in consumers.get(name, []):
    if node.op_type == "Shape" or (node.op_type == "Conv" and k == 0):
      continue
    through = (node.op_type in PASS_THROUGH and k == 0) or (node.op_type == "Concat" and _attr(node, "axis") == 1)
    if not through or not _feeds_convs_only(node.output[0], consumers, graph_outputs):
      return False
  return True


def _remap_inputs(weight: np.ndarray, layout: list[tuple[int, int]] | None) -> np.ndarray:
  """Conv weight [O, I, kh, kw] with its input channels spread over the padded ``layout`` (pieces
  (width, padded width) in order), zeros on the padding."""
  if layout is None:
    return weight
  if sum(w for w, _ in layout) != weight.shape[1]:
    raise ValueError(f"conv weight has {weight.shape[1]} input channels, its input's layout {layout} has "
                     f"{sum(w for w, _ in layout)}")
  out = np.zeros((weight.shape[0], sum(p for _, p in layout), *weight.shape[2:]), weight.dtype)
  src = dst = 0
  for w, p in layout:
    out[:, dst:dst + w] = weight[:, src:src + w]
    src, dst = src + w, dst + p
  return out


def _static_dims(graph, axes: slice) -> dict[str, tuple[int, ...]]:
  """The ``axes`` of each 4-D tensor whose shape the export recorded with those sizes static."""
  out = {}
  for v in list(graph.value_info) + list(graph.input) + list(graph.output):
    dims = v.type.tensor_type.shape.dim
    if len(dims) == 4 and all(d.HasField("dim_value") for d in dims[axes]):
      out[v.name] = tuple(d.dim_value for d in dims[axes])
  return out


def _size_from_shape_concat(node, made_by: dict, inits: dict) -> tuple[int, ...] | None:
  """The constant spatial size of a Resize the export sized as ``Concat(Shape(input)[0:2], [H, W])``."""
  from onnx import numpy_helper

  cat = made_by.get(node.input[3])
  if cat is None or cat.op_type != "Concat" or len(cat.input) != 2 or cat.input[1] not in inits:
    return None
  shape = made_by.get(cat.input[0])
  if shape is None or shape.op_type != "Shape" or shape.input[0] != node.input[0] or _attr(shape, "start", 0) != 0 \
          or _attr(shape, "end") != 2:
    return None
  return tuple(int(v) for v in numpy_helper.to_array(inits[cat.input[1]]))


def _scale(n_in: int, n_out: int) -> np.float32:
  """The float32 factor that turns ``n_in`` into ``n_out`` (floor(n_in * s) = n_out) whether the product is
  taken in float32 or float64 (5 / 3 rounds down in float32, so it is raised by an ulp)."""
  s = np.float32(n_out / n_in)
  while min(np.floor(np.float32(n_in) * s), np.floor(n_in * np.float64(s))) < n_out:
    s = np.nextafter(s, np.float32(np.inf))
  return s


def constant_resize_scales(proto) -> int:
  """Give each Resize that the export sized from its input's shape constant scales instead (the same
  output size; onnxruntime then runs no shape arithmetic for it per frame, and a whole-number one in the
  NCHWc layout); returns how many were changed. Needs the input's recorded shape."""
  from onnx import numpy_helper

  graph = proto.graph
  sizes = _static_dims(graph, slice(2, 4))
  made_by = {o: n for n in graph.node for o in n.output}
  inits = {t.name: t for t in graph.initializer}
  changed = 0
  for node in graph.node:
    if node.op_type != "Resize" or len(node.input) < 4 or not node.input[3]:
      continue
    a = sizes.get(node.input[0])
    b = sizes.get(node.output[0]) or _size_from_shape_concat(node, made_by, inits)
    if a is None or b is None or len(b) != 2:
      continue
    name = f"{node.output[0]}_scales"
    scales = np.array([1, 1, _scale(a[0], b[0]), _scale(a[1], b[1])], np.float32)
    graph.initializer.append(numpy_helper.from_array(scales, name))
    del node.input[2:]
    node.input.append(name)
    changed += 1
  return changed


def drop_unused_nodes(proto) -> int:
  """Remove the nodes (and initializers) no graph output depends on, e.g. the shape arithmetic a Resize
  given constant scales or sizes no longer reads (onnxruntime would run them every frame); returns how
  many nodes were removed."""
  graph = proto.graph
  needed = {o.name for o in graph.output}
  kept = []
  for node in reversed(list(graph.node)):  # the graph is in topological order
    if any(o in needed for o in node.output):
      kept.append(node)
      needed.update(i for i in node.input if i)
  dropped = len(graph.node) - len(kept)
  del graph.node[:]
  graph.node.extend(reversed(kept))
  inits = [t for t in graph.initializer if t.name in needed]
  del graph.initializer[:]
  graph.initializer.extend(inits)
  return dropped


def pad_channels(proto, multiple: int = 16) -> int:
  """Pad the hidden convolutions of ``proto`` (an ONNX ModelProto, changed in place) to ``multiple``
  output channels; returns how many convolutions were widened. Raises ValueError on a graph it cannot
  pad safely (a grouped convolution, a padded tensor reaching an op that would see the extra channels)."""
  from onnx import numpy_helper

  if multiple < 1:
    raise ValueError(f"channel multiple must be >= 1, got {multiple}")
  graph = proto.graph
  inits = {t.name: t for t in graph.initializer}
  consumers = _consumers(graph)
  outputs = {o.name for o in graph.output}
  channels = _static_dims(graph, slice(1, 2))
  layout: dict[str, list[tuple[int, int]]] = {}
  widened, weights_done = 0, set()
  for node in graph.node:
    padded_in = [name for name in node.input if name in layout]
    if node.op_type == "Conv":
      if node.input[1] not in inits or _attr(node, "group", 1) != 1 or node.input[1] in weights_done:
        raise ValueError(f"cannot pad conv {node.name!r}: its weights must be initializers of a float model "
                         "(pad before quantizing), used by it alone, and its group 1")
      weights_done.add(node.input[1])
      w = _remap_inputs(numpy_helper.to_array(inits[node.input[1]]), layout.get(node.input[0]))
      n_out = w.shape[0]
      if _feeds_convs_only(node.output[0], consumers, outputs):
        n_pad = math.ceil(n_out / multiple) * multiple
        if n_pad > n_out:
          w = np.concatenate([w, np.zeros((n_pad - n_out, *w.shape[1:]), w.dtype)])
          if len(node.input) > 2 and node.input[2]:
            b = numpy_helper.to_array(inits[node.input[2]])
            b = np.concatenate([b, np.zeros(n_pad - n_out, b.dtype)])
            inits[node.input[2]].CopyFrom(numpy_helper.from_array(b, node.input[2]))
          widened += 1
        layout[node.output[0]] = [(n_out, n_pad)]
      inits[node.input[1]].CopyFrom(numpy_helper.from_array(w, node.input[1]))
    elif node.op_type in PASS_THROUGH and node.input[0] in layout:
      layout[node.output[0]] = layout[node.input[0]]
    elif node.op_type == "Concat" and padded_in:
      unknown = [name for name in node.input if name not in layout and name not in channels]
      if _attr(node, "axis") != 1 or unknown:
        raise ValueError(f"cannot pad: concat {node.name!r} joins padded tensors with {unknown} of unknown width")
      layout[node.output[0]] = [piece for name in node.input
                                for piece in (layout[name] if name in layout else [(channels[name][0],) * 2])]
    elif padded_in and node.op_type != "Shape":
      raise ValueError(f"cannot pad: {node.op_type} {node.name!r} takes the padded tensor {padded_in[0]!r}")
  return widened


def simplify_resizes(proto) -> dict[str, int]:
  """Constant Resize scales (:func:`constant_resize_scales`) and the shape arithmetic they made unused
  removed (:func:`drop_unused_nodes`), in place; returns the counts."""
  return {"resizes_with_scales": constant_resize_scales(proto), "nodes_dropped": drop_unused_nodes(proto)}


def pad_for_cpu(proto, multiple: int = 16) -> tuple[object, dict[str, int]]:
  """(new ModelProto, counts) of ``proto`` with its Resizes simplified (:func:`simplify_resizes`) and its
  hidden channels padded to ``multiple`` (:func:`pad_channels`); its metadata gains :data:`PADDING_KEY`.
  Same outputs up to float rounding."""
  import onnx

  proto = onnx.ModelProto.FromString(proto.SerializeToString())
  counts = simplify_resizes(proto) | {"convs_widened": pad_channels(proto, multiple)}
  del proto.graph.value_info[:]  # channel counts changed: infer the shapes again
  proto = onnx.shape_inference.infer_shapes(proto)
  entry = next((p for p in proto.metadata_props if p.key == PADDING_KEY), None) or proto.metadata_props.add()
  entry.key, entry.value = PADDING_KEY, str(multiple)
  onnx.checker.check_model(proto)
  return proto, counts


def conv_macs(proto) -> int | None:
  """Multiply-adds of the convolutions of one frame (batch 1) of an ONNX model as its graph states them,
  zero channels included (the sum of :func:`omnistair.perception.recon_profile.conv_levels`); None when a
  convolution's output size or weight is unknown."""
  levels = conv_levels(proto)
  return None if levels is None else sum(lv["macs"] for lv in levels.values())

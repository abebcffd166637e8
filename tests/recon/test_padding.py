"""Channel padding of exported networks (omnistair.recon.padding): same outputs, widths a multiple of the block."""

import json

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from onnx import TensorProto, helper, numpy_helper

from omnistair.cli.main import main
from omnistair.perception.recon_onnx import SHIPPED_INT8_MODEL, SHIPPED_LIGHT_MODEL, ReconRunner
from omnistair.perception.recon_profile import CONV_OPS, profile_recon
from omnistair.recon.dataset import load_split
from omnistair.recon.export import export_onnx
from omnistair.recon.models import NetConfig, count_macs
from omnistair.recon.padding import PADDING_KEY, _scale, conv_macs, pad_for_cpu, simplify_resizes
from omnistair.recon.checkpoint import load_checkpoint


def _conv_widths(proto) -> list[int]:
  inits = {t.name: t for t in proto.graph.initializer}
  return [numpy_helper.to_array(inits[n.input[1]]).shape[0] for n in proto.graph.node if n.op_type == "Conv"]


def _run(proto, feeds: dict) -> list[np.ndarray]:
  return ort.InferenceSession(proto.SerializeToString(), providers=["CPUExecutionProvider"]).run(None, feeds)


def _graph(nodes, inits, out_channels: int):
  x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 3, 6, 4])
  y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, out_channels, None, None])
  g = helper.make_graph(nodes, "g", [x], [y], [numpy_helper.from_array(v, k) for k, v in inits.items()])
  return helper.make_model(g, opset_imports=[helper.make_opsetid("", 18)])


def _weights(*shape, seed=0):
  return np.random.default_rng(seed).normal(size=shape).astype(np.float32)


def test_a_hidden_conv_is_widened_and_the_next_conv_reads_each_concat_piece_where_it_now_lies():
  # x -> Conv A (3 -> 5) -> Relu r -> [r, r pooled and resized back] concat (10) -> Conv B (10 -> 3) = y
  nodes = [helper.make_node("Conv", ["x", "wa", "ba"], ["a"], pads=[1, 1, 1, 1]),
           helper.make_node("Relu", ["a"], ["r"]),
           helper.make_node("MaxPool", ["r"], ["p"], kernel_shape=[2, 2], strides=[2, 2], ceil_mode=1),
           helper.make_node("Resize", ["p", "", "scales"], ["u"], mode="linear"),
           helper.make_node("Concat", ["r", "u"], ["c"], axis=1),
           helper.make_node("Conv", ["c", "wb"], ["y"])]
  inits = {"wa": _weights(5, 3, 3, 3), "ba": _weights(5, seed=1), "wb": _weights(3, 10, 1, 1, seed=2),
           "scales": np.array([1, 1, 2, 2], np.float32)}
  model = _graph(nodes, inits, 3)
  feeds = {"x": _weights(1, 3, 6, 4, seed=3)}
  padded, counts = pad_for_cpu(model, 8)
  assert counts["convs_widened"] == 1
  assert _conv_widths(padded) == [8, 3]  # the output conv keeps its width
  w_b = {t.name: numpy_helper.to_array(t) for t in padded.graph.initializer}["wb"]
  assert w_b.shape == (3, 16, 1, 1)
  np.testing.assert_array_equal(w_b[:, 5:8], 0)  # the padding of the first piece
  np.testing.assert_array_equal(w_b[:, 8:13], inits["wb"][:, 5:10])  # the second piece moved
  np.testing.assert_allclose(_run(padded, feeds)[0], _run(model, feeds)[0], atol=1e-5)
  assert {p.key: p.value for p in padded.metadata_props}[PADDING_KEY] == "8"


def test_a_concat_with_an_unpadded_tensor_of_known_width_keeps_that_piece_as_it_is():
  # x (3 channels, from the graph input's shape) joined to Conv A's 5 padded to 8: Conv B reads [8 + 3]
  nodes = [helper.make_node("Conv", ["x", "wa"], ["a"]), helper.make_node("Relu", ["a"], ["r"]),
           helper.make_node("Concat", ["r", "x"], ["c"], axis=1), helper.make_node("Conv", ["c", "wb"], ["y"])]
  model = _graph(nodes, {"wa": _weights(5, 3, 1, 1), "wb": _weights(2, 8, 1, 1, seed=1)}, 2)
  padded, counts = pad_for_cpu(model, 8)
  w_b = {t.name: numpy_helper.to_array(t) for t in padded.graph.initializer}["wb"]
  assert counts["convs_widened"] == 1 and w_b.shape == (2, 11, 1, 1)
  feeds = {"x": _weights(1, 3, 6, 4, seed=3)}
  np.testing.assert_allclose(_run(padded, feeds)[0], _run(model, feeds)[0], atol=1e-5)


def test_a_conv_whose_output_reaches_another_op_keeps_its_width():
  nodes = [helper.make_node("Conv", ["x", "wa"], ["a"]), helper.make_node("Relu", ["a"], ["r"]),
           helper.make_node("Add", ["r", "r"], ["s"]), helper.make_node("Conv", ["s", "wb"], ["y"])]
  model = _graph(nodes, {"wa": _weights(5, 3, 1, 1), "wb": _weights(2, 5, 1, 1)}, 2)
  padded, counts = pad_for_cpu(model, 8)
  assert counts["convs_widened"] == 0 and _conv_widths(padded) == [5, 2]


def test_a_grouped_conv_or_a_shared_weight_is_refused_with_the_conv_named():
  nodes = [helper.make_node("Conv", ["x", "wa"], ["y"], group=3, name="grouped")]
  with pytest.raises(ValueError, match="grouped"):
    pad_for_cpu(_graph(nodes, {"wa": _weights(6, 1, 1, 1)}, 6), 8)
  nodes = [helper.make_node("Conv", ["x", "w"], ["a"]), helper.make_node("Conv", ["a", "w"], ["y"], name="again")]
  with pytest.raises(ValueError, match="again"):
    pad_for_cpu(_graph(nodes, {"w": _weights(3, 3, 1, 1)}, 3), 8)


def test_a_resize_sized_from_its_input_gets_constant_scales_and_its_shape_arithmetic_is_dropped():
  # y = Resize(x) to 7 x 5 (not a whole-number scale of 6 x 4), sized as the export writes it:
  # Concat(Shape(x)[0:2], [7, 5]); an unused Shape of x besides
  nodes = [helper.make_node("Shape", ["x"], ["nc"], start=0, end=2),
           helper.make_node("Concat", ["nc", "hw"], ["sz"], axis=0),
           helper.make_node("Resize", ["x", "", "", "sz"], ["y"], mode="linear"),
           helper.make_node("Shape", ["x"], ["unused"])]
  model = _graph(nodes, {"hw": np.array([7, 5], np.int64), "spare": np.zeros(3, np.float32)}, 3)
  simple = onnx.ModelProto.FromString(model.SerializeToString())
  counts = simplify_resizes(simple)
  assert counts == {"resizes_with_scales": 1, "nodes_dropped": 3}
  assert [n.op_type for n in simple.graph.node] == ["Resize"]
  scales = numpy_helper.to_array(simple.graph.initializer[0])
  assert len(simple.graph.initializer) == 1 and scales[3] == 1.25  # the unused initializers went
  assert int(np.float32(6) * scales[2]) == 7 and abs(scales[2] - 7 / 6) < 1e-6
  onnx.checker.check_model(simple)
  feeds = {"x": _weights(1, 3, 6, 4, seed=3)}
  out = _run(simple, feeds)[0]
  assert out.shape == (1, 3, 7, 5)
  np.testing.assert_allclose(out, _run(model, feeds)[0], atol=1e-6)


def test_a_3_to_5_resize_gets_a_scale_raised_until_float32_gives_5():
  s = _scale(3, 5)
  assert np.floor(3 * np.float64(np.float32(5 / 3))) == 4  # the float32 nearest 5 / 3, taken in float64
  assert s > np.float32(5 / 3) and np.floor(3 * np.float64(s)) == 5 and s - 5 / 3 < 1e-6
  assert _scale(4, 8) == 2 and _scale(4, 7) == np.float32(1.75)


def test_a_resize_whose_sizes_do_not_come_from_its_own_input_is_left_alone():
  # sizes from the shape of another tensor (z) must not be taken as constant
  z = helper.make_tensor_value_info("z", TensorProto.FLOAT, [1, 3, None, None])
  nodes = [helper.make_node("Shape", ["z"], ["nc"], start=0, end=2),
           helper.make_node("Concat", ["nc", "hw"], ["sz"], axis=0),
           helper.make_node("Resize", ["x", "", "", "sz"], ["y"], mode="linear")]
  model = _graph(nodes, {"hw": np.array([7, 5], np.int64)}, 3)
  model.graph.input.append(z)
  counts = simplify_resizes(model)
  assert counts == {"resizes_with_scales": 0, "nodes_dropped": 0} and len(model.graph.node) == 3


PER_LEVEL_WIDTHS = {"encoder_channels": (12, 20, 36, 52), "decoder_channels": (24, 20, 36, 52)}


@pytest.mark.parametrize("model,widths", [("egau", {}), ("baseline", {}), ("egau", PER_LEVEL_WIDTHS)])
def test_a_padded_export_gives_the_unpadded_outputs_with_every_hidden_width_a_multiple_of_16(
    synthetic_data, train_and_export, tmp_path, model, widths):
  ckpt, padded_path = train_and_export(synthetic_data, tmp_path, net=NetConfig(model=model, **widths))
  plain_path = tmp_path / "plain.onnx"
  meta = export_onnx(ckpt, plain_path, channel_multiple=1)
  assert PADDING_KEY not in meta
  plain, padded = onnx.load(plain_path), onnx.load(padded_path)
  assert any(w % 16 for w in _conv_widths(plain))  # the trained widths (26, 30, ...) are not
  assert all(w % 16 == 0 for w in _conv_widths(padded) if w > 1)  # only the 1-channel heads stay
  assert {p.key: p.value for p in padded.metadata_props}[PADDING_KEY] == "16"
  resizes = [n for n in padded.graph.node if n.op_type == "Resize"]
  assert resizes and all(len(n.input) == 3 for n in resizes)  # constant scales, 4 x 3 -> 7 x 5 too
  assert not any(n.op_type == "Shape" and "sparse_height" not in n.input for n in padded.graph.node)
  torch_model, _ = load_checkpoint(ckpt)
  assert conv_macs(plain) == count_macs(torch_model) < conv_macs(padded)  # the zero channels cost multiply-adds
  fr = load_split(synthetic_data, "test", 40)
  a, b = ReconRunner(plain_path).run(fr.raw, fr.invalid), ReconRunner(padded_path).run(fr.raw, fr.invalid)
  # the padded file runs other onnxruntime kernels (blocked, not im2col): float32 rounding only
  assert np.abs(a.height - b.height).max() <= 1e-5 and np.abs(a.edge_prob - b.edge_prob).max() <= 1e-5


def test_recon_pad_widens_an_unpadded_file_once_and_refuses_an_int8_model(synthetic_data, train_and_export,
                                                                          tmp_path, capsys):
  ckpt, _ = train_and_export(synthetic_data, tmp_path)
  plain = tmp_path / "plain.onnx"
  export_onnx(ckpt, plain, channel_multiple=1)
  assert main(["recon", "pad", "--onnx", str(plain), "--out", str(tmp_path / "p.onnx")]) == 0
  lines = capsys.readouterr().out.strip().splitlines()
  assert int(lines[0].split(": ")[1].split()[0]) > 0  # "wrote FILE: N convs widened ..."
  assert json.loads(lines[1])["max_abs_height_diff_m"] <= 1e-5
  assert main(["recon", "pad", "--onnx", str(tmp_path / "p.onnx"), "--out", str(tmp_path / "pp.onnx")]) == 0
  assert capsys.readouterr().out.startswith(f"wrote {tmp_path / 'pp.onnx'}: 0 convs widened to a multiple of 16, "
                                            "0 resizes given constant scales, 0 unused")
  assert main(["recon", "pad", "--onnx", str(SHIPPED_INT8_MODEL), "--out", str(tmp_path / "q.onnx")]) == 2
  assert "float model" in capsys.readouterr().err


def test_the_light_model_profile_covers_all_its_convolutions_on_the_four_levels():
  res = profile_recon(SHIPPED_LIGHT_MODEL, runs=5, warmup=2)
  proto = onnx.load(str(SHIPPED_LIGHT_MODEL))
  levels = res["conv_levels"]
  assert [tuple(lv["size"]) for lv in levels] == [(28, 20), (14, 10), (7, 5), (4, 3)]
  # the graph's convolutions and multiply-adds, the same on every CPU (onnxruntime's blocked kernels widen
  # the 1-channel heads to their SIMD block, 8 outputs with AVX2 and 16 with AVX-512; that is not counted)
  assert sum(lv["nodes"] for lv in levels) == sum(n.op_type == "Conv" for n in proto.graph.node)
  assert sum(lv["macs"] for lv in levels) == conv_macs(proto)
  assert all(lv["kernels"] >= 1 and lv["us_per_run"] > 0 and lv["gmacs_per_s"] > 0 for lv in levels)
  # every conv kernel's time lies in one of the levels (float sums of the same durations in another order)
  conv_us = sum(us for op, us in res["ops_us_per_run"].items() if op in CONV_OPS)
  assert sum(lv["us_per_run"] for lv in levels) == pytest.approx(conv_us, rel=1e-9)
  assert res["runs"] == 5 and conv_us > 0

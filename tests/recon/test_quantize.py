"""Int8 quantization of a shipped EGAU (the light one, which takes no cell inputs): runs in the same
runner, stays close to float, keeps full-resolution convs and concats float."""

import json

import numpy as np
import pytest

from omnistair.perception.recon_onnx import SHIPPED_LIGHT_MODEL as SHIPPED_MODEL
from omnistair.perception.recon_onnx import ReconModelError, ReconRunner
from omnistair.recon.dataset import FrameArrays, load_split
from omnistair.recon.models import egau_config
from omnistair.recon.quantize import QUANT_KEY, quantize_onnx


@pytest.fixture(scope="module")
def int8_model(synthetic_data, tmp_path_factory):
  out = tmp_path_factory.mktemp("int8") / "egau_int8.onnx"
  info = quantize_onnx(SHIPPED_MODEL, out, load_split(synthetic_data, "train"), frames=16, seed=0)
  return out, info


def test_int8_model_runs_close_to_float_and_is_smaller(int8_model, synthetic_data):
  path, info = int8_model
  fr = load_split(synthetic_data, "test")
  a = ReconRunner(SHIPPED_MODEL, num_threads=1).run(fr.raw, fr.invalid)
  q = ReconRunner(path, num_threads=1)
  b = q.run(fr.raw, fr.invalid)
  assert b.height.shape == fr.raw.shape and b.height.dtype == np.float32
  # mean difference under 5 mm (0.23 mm on an AVX2 EPYC, whose int8 kernels differ from AVX-512's)
  assert np.abs(a.height - b.height).mean() < 0.005
  assert path.stat().st_size < 0.4 * SHIPPED_MODEL.stat().st_size
  meta = json.loads(q.metadata[QUANT_KEY])
  assert meta["calibration"]["frames"] == 16 and q.params == ReconRunner(SHIPPED_MODEL).params


def test_full_resolution_convs_stay_float(int8_model):
  import onnx

  path, info = int8_model
  m = onnx.load(str(path))
  produced_by = {o: n.op_type for n in m.graph.node for o in n.output}
  convs = [n for n in m.graph.node if n.op_type == "Conv"]
  float_convs = {n.name for n in convs if produced_by.get(n.input[1]) != "DequantizeLinear"}
  assert float_convs == {n.name for n in convs if n.name in info["float_nodes"]}
  assert len(float_convs) == 9 and len(convs) - len(float_convs) == 21  # the 28 x 20 level: 2 + 5 + 2 heads
  # the full-resolution concats (the input stack, the two streams' last levels) give float outputs
  quantized = {n.input[0] for n in m.graph.node if n.op_type == "QuantizeLinear"}
  concats = [n for n in m.graph.node if n.op_type == "Concat" and n.name in info["float_nodes"]]
  assert len(concats) == 3 and not any(n.output[0] in quantized for n in concats)
  assert any(n.op_type == "Concat" and n.output[0] in quantized for n in m.graph.node)  # coarser ones are int8


def test_bad_sources_and_calibration_are_clear_errors(int8_model, synthetic_data, tmp_path):
  path, _ = int8_model
  fr = load_split(synthetic_data, "train")
  with pytest.raises(ReconModelError, match="already quantized"):
    quantize_onnx(path, tmp_path / "q.onnx", fr)
  with pytest.raises(ReconModelError, match="not found"):
    quantize_onnx(tmp_path / "missing.onnx", tmp_path / "q.onnx", fr)
  with pytest.raises(ValueError, match="calibration frame"):
    quantize_onnx(SHIPPED_MODEL, tmp_path / "q.onnx", FrameArrays.empty())


def test_cli_quantize_reports_bad_data(tmp_path):
  from omnistair.cli.main import main

  assert main(["recon", "quantize", "--data", str(tmp_path / "nowhere"), "--out", str(tmp_path / "q.onnx")]) == 2


def test_calibration_frames_feed_the_cell_inputs_the_model_takes(synthetic_data):
  from omnistair.recon.quantize import _Frames

  fr = load_split(synthetic_data, "train")
  with pytest.raises(ValueError, match=r"cell inputs \['cell_offset'\] that the calibration data lacks"):
    _Frames(fr, np.arange(2), ("cell_offset",))
  fr.cell_offset = np.zeros(fr.raw.shape + (2,), np.float32)
  feed = _Frames(fr, np.arange(2), ("cell_offset",)).get_next()
  assert set(feed) == {"sparse_height", "invalid", "cell_offset"} and feed["cell_offset"].shape == (1, 28, 20, 2)


def test_the_off_centre_rule_stays_float_in_an_int8_model(synthetic_data, tmp_path, train_and_export):
  import shutil

  import onnx

  data = tmp_path / "d"
  shutil.copytree(synthetic_data, data)
  rng = np.random.default_rng(0)

  def add(fr):
    off = rng.uniform(-0.4, 0.4, fr.raw.shape + (2,))
    fr.cell_offset = np.where(fr.invalid[..., None], 0.0, off).astype(np.float32)

  _, float_model = train_and_export(data, tmp_path, add, net=egau_config(8, max_cell_offset=0.25))
  info = quantize_onnx(float_model, tmp_path / "q.onnx", load_split(data, "train"), frames=8, seed=0)
  m = onnx.load(str(tmp_path / "q.onnx"))
  produced_by = {o: n.op_type for n in m.graph.node for o in n.output}
  pools = [n for n in m.graph.node if n.op_type == "MaxPool"]
  rule = [n.name for n in pools if n.name in info["float_nodes"]]
  assert len(rule) == 3  # the 3 x 3 pools of off_centre_cells: heights high, heights low, holes
  assert all(produced_by.get(n.input[0]) != "DequantizeLinear" for n in pools if n.name in rule)
  fr = load_split(data, "test")
  a = ReconRunner(float_model, num_threads=1).run(fr.raw, fr.invalid, fr.cell_inputs())
  b = ReconRunner(tmp_path / "q.onnx", num_threads=1).run(fr.raw, fr.invalid, fr.cell_inputs())
  assert np.abs(a.height - b.height).mean() < 0.005

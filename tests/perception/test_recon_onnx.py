"""The onnxruntime reconstruction runner: parity with torch on real frames, no torch import, bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest

from omnistair.grid import GRID, NX, NY
from omnistair.perception.guardrails import GuardrailCfg
from omnistair.perception.local_map import LocalMap
from omnistair.perception.recon_onnx import (SHIPPED_LIGHT_MODEL, SHIPPED_MODEL, ReconInputError, ReconModelError,
                                              ReconRunner, rolling_map_cfg)
from omnistair.perception.rolling_map import RollingMapCfg

PARITY = 1e-4
"""Largest |torch - onnxruntime| (m, and in edge probability) on the same weights: two convolution
implementations round float32 differently, onnxruntime's kernels by the CPU's ISA (3e-8 on an AVX2 EPYC)."""


@pytest.fixture(scope="module")
def real_frames():
  """Frames of the real simulated pipeline (Mid-360 ray casting, ray drop, rolling map) on stairs."""
  from omnistair.sim.pipeline import generate_frames
  from omnistair.terrain.curriculum import sample_terrain

  spec = sample_terrain("stairs_up", 6, np.random.default_rng(0))
  fr = list(generate_frames(spec, seed=3, n_frames=12))
  raw = np.stack([f.raw for f in fr])
  inv = np.stack([f.invalid for f in fr])
  gt = np.stack([f.gt for f in fr])
  cells = {"cell_offset": np.stack([f.cell_offset for f in fr])}
  assert inv.any() and (~inv).any()
  return raw, inv, gt, cells


def _synthetic_train_and_export(d, train_and_export, add_cell_inputs=None, **train_kw):
  """``train_and_export`` (tests/conftest.py) on 40 synthetic frames made in ``d``."""
  from omnistair.recon.generate import GenerateConfig, generate_dataset

  generate_dataset(GenerateConfig(out=str(d / "data"), frames=40, frames_per_terrain=20, heldout_frames=0,
                                  workers=1, source="synthetic"), progress=False)
  return train_and_export(d / "data", d, add_cell_inputs, **train_kw)


@pytest.fixture(scope="module")
def exported(tmp_path_factory, train_and_export):
  """A full-size EGAU after 2 training steps, exported to ONNX."""
  return _synthetic_train_and_export(tmp_path_factory.mktemp("onnx"), train_and_export)


def test_torch_onnxruntime_parity_on_real_frames(exported, real_frames):
  from omnistair.recon.checkpoint import load_checkpoint
  from omnistair.recon.evaluate import predict

  ckpt, path = exported
  raw, inv, _, _ = real_frames
  model, _ = load_checkpoint(ckpt)
  th, te = predict(model, raw, inv)
  r = ReconRunner(path, num_threads=1)
  assert r.params == 2791947 and "CPUExecutionProvider" in r.providers
  out = r.run(raw, inv)
  assert out.height.shape == raw.shape and out.height.dtype == np.float32
  assert np.abs(out.height - th).max() <= PARITY
  assert np.abs(out.edge_prob - te).max() <= PARITY
  one = r.run(raw[0], inv[0])  # single map, no batch axis
  assert one.height.shape == (NX, NY) and np.abs(one.height - th[0]).max() <= PARITY


def test_metadata_records_grid_version_and_normalisation(exported):
  r = ReconRunner(exported[1])
  grid = json.loads(r.metadata["omnistair.grid"])
  assert grid == {"nx": 28, "ny": 20, "resolution": 0.05, "x_min": -0.7, "y_min": -0.5}
  norm = json.loads(r.metadata["omnistair.normalization"])
  assert norm["height_scale"] == 0.5 and norm["residual_input"] is True
  assert r.metadata["omnistair.version"]


def test_runner_does_not_import_torch(exported, tmp_path):
  code = ("import sys, numpy as np\n"
          "from omnistair.perception.recon_onnx import ReconRunner\n"
          f"r = ReconRunner({str(exported[1])!r})\n"
          "r.run(np.zeros((28, 20), np.float32), np.ones((28, 20), bool))\n"
          "assert 'torch' not in sys.modules, 'torch was imported'\n")
  subprocess.run([sys.executable, "-c", code], check=True)


def test_reconstruct_local_map(exported, real_frames):
  raw, inv, _, _ = real_frames
  lm = LocalMap(raw[0], inv[0], t=1.5, info={"src": "rolling"})
  dense, edge = ReconRunner(exported[1]).reconstruct(lm)
  assert dense.coverage == 1.0 and dense.t == 1.5 and dense.info["reconstructed"]
  assert edge.shape == GRID.shape and (edge >= 0).all() and (edge <= 1).all()


def test_bad_inputs_name_the_problem(exported):
  r = ReconRunner(exported[1])
  h = np.zeros((NX, NY), np.float32)
  m = np.zeros((NX, NY), bool)
  with pytest.raises(ReconInputError, match="mask is missing"):
    r.run(h, None)
  with pytest.raises(ReconInputError, match=r"must be \[28, 20\]"):
    r.run(np.zeros((20, 28), np.float32), np.zeros((20, 28), bool))
  with pytest.raises(ReconInputError, match="mask shape"):
    r.run(h, np.zeros((1, NX, NY), bool))
  with pytest.raises(ReconInputError, match="dtype must be float32"):
    r.run(h.astype(np.int32), m)
  with pytest.raises(ReconInputError, match="mask dtype must be bool"):
    r.run(h, m.astype(np.float32))
  bad = h.copy()
  bad[3, 4] = np.nan
  with pytest.raises(ReconInputError, match="1 NaN/inf"):
    r.run(bad, m)


def test_a_model_that_fills_off_centre_cells_takes_the_offset_runs_at_parity_and_asks_for_it(
    tmp_path, real_frames, train_and_export):
  from omnistair.recon.checkpoint import load_checkpoint
  from omnistair.recon.evaluate import predict
  from omnistair.recon.models import egau_config

  def add(fr):
    rng = np.random.default_rng(1)
    off = rng.uniform(-0.4, 0.4, fr.raw.shape + (2,))
    fr.cell_offset = np.where(fr.invalid[..., None], 0.0, off).astype(np.float32)

  ckpt, path = _synthetic_train_and_export(tmp_path, train_and_export, add,
                                           net=egau_config(8, max_cell_offset=0.25))
  raw, inv, _, cells = real_frames
  r = ReconRunner(path, num_threads=1)
  assert r.cell_inputs == ("cell_offset",)
  assert [i.name for i in r.session.get_inputs()] == ["sparse_height", "invalid", "cell_offset"]
  assert r.metadata["omnistair.inputs"].endswith("; cell_offset float32 [B,28,20,2] (LocalMap.info: xy centroid "
                                                 "of the chosen returns relative to the cell centre (cells); "
                                                 "invalid cells must hold 0)")
  th, _ = predict(load_checkpoint(ckpt)[0], raw, inv, cells)
  assert np.abs(r.run(raw, inv, cells).height - th).max() <= PARITY
  import torch

  from omnistair.recon.models import off_centre_cells

  far = off_centre_cells(torch.from_numpy(raw), torch.from_numpy(inv), torch.from_numpy(cells["cell_offset"]),
                         0.25).numpy()
  assert far.any()  # real frames have off-centre cells beside holes or steps
  centred = {"cell_offset": np.zeros_like(cells["cell_offset"])}  # the same cells as holes, nothing else off centre
  as_holes = r.run(np.where(far, 0.0, raw).astype(np.float32), inv | far, centred).height
  np.testing.assert_allclose(r.run(raw, inv, cells).height, as_holes, atol=1e-6)
  one = r.run(raw[0], inv[0], {k: v[0] for k, v in cells.items()})
  assert np.abs(one.height - th[0]).max() <= PARITY
  dense, _ = r.reconstruct(LocalMap(raw[0], inv[0], t=2.0, info={k: v[0] for k, v in cells.items()}),
                           GuardrailCfg(enabled=False))  # the bare network (tests/perception/test_guardrails.py)
  assert np.abs(dense.height - th[0]).max() <= PARITY  # the rolling map's info supplies the offset
  with pytest.raises(ReconInputError, match="takes the cell input 'cell_offset'"):
    r.run(raw, inv)
  with pytest.raises(ReconInputError, match="takes the cell input 'cell_offset'"):
    r.reconstruct(LocalMap(raw[0], inv[0], info={}))
  off = cells["cell_offset"]
  with pytest.raises(ReconInputError, match=r"'cell_offset' must be \[12, 28, 20, 2\]"):
    r.run(raw, inv, {"cell_offset": off[..., 0]})
  with pytest.raises(ReconInputError, match="'cell_offset' dtype must be float32"):
    r.run(raw, inv, {"cell_offset": off.astype(np.int8)})
  bad = off.copy()
  bad[0, 1, 2, 0] = np.inf
  with pytest.raises(ReconInputError, match="'cell_offset' contains 1 NaN/inf values; invalid cells must hold 0"):
    r.run(raw, inv, {"cell_offset": bad})
  # a model without cell inputs ignores those given
  plain = ReconRunner(SHIPPED_LIGHT_MODEL, num_threads=1)
  assert plain.cell_inputs == () and np.array_equal(plain.run(raw, inv, cells).height, plain.run(raw, inv).height)


def test_a_model_that_marks_off_centre_cells_in_an_input_runs_at_parity(tmp_path, real_frames, train_and_export):
  from omnistair.recon.checkpoint import load_checkpoint
  from omnistair.recon.evaluate import predict
  from omnistair.recon.models import egau_config

  def add(fr):
    off = np.random.default_rng(1).uniform(-0.4, 0.4, fr.raw.shape + (2,))
    fr.cell_offset = np.where(fr.invalid[..., None], 0.0, off).astype(np.float32)

  ckpt, path = _synthetic_train_and_export(tmp_path, train_and_export, add,
                                           net=egau_config(8, max_cell_offset=0.25, off_centre_input=True))
  raw, inv, _, cells = real_frames
  r = ReconRunner(path, num_threads=1)
  assert r.cell_inputs == ("cell_offset",) and json.loads(r.metadata["omnistair.net_config"])["off_centre_input"]
  th, _ = predict(load_checkpoint(ckpt)[0], raw, inv, cells)
  assert np.abs(r.run(raw, inv, cells).height - th).max() <= PARITY


def test_bad_model_files_name_the_problem(tmp_path, exported):
  with pytest.raises(ReconModelError, match="not found"):
    ReconRunner(tmp_path / "missing.onnx")
  corrupt = tmp_path / "corrupt.onnx"
  corrupt.write_bytes(exported[1].read_bytes()[:5000])
  with pytest.raises(ReconModelError, match="corrupt"):
    ReconRunner(corrupt)
  import onnx
  from onnx import TensorProto, helper

  g = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g",
                        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])],
                        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])])
  foreign = tmp_path / "foreign.onnx"
  onnx.save(helper.make_model(g, opset_imports=[helper.make_opsetid("", 18)]), foreign)
  with pytest.raises(ReconModelError, match="not an omnistair reconstruction model"):
    ReconRunner(foreign)
  proto = onnx.load(str(exported[1]))
  for p in proto.metadata_props:
    if p.key == "omnistair.grid":
      p.value = json.dumps({"nx": 32, "ny": 32, "resolution": 0.05, "x_min": -0.8, "y_min": -0.8})
  other_grid = tmp_path / "grid.onnx"
  onnx.save(proto, other_grid)
  with pytest.raises(ReconModelError, match="differs from omnistair.grid.GRID"):
    ReconRunner(other_grid)


@pytest.mark.parametrize("name,params", [("egau.onnx", 2792181), ("egau_light.onnx", 1058442)])
def test_shipped_models_load_and_beat_telea_on_real_frames(name, params, real_frames):
  from omnistair.perception.metrics import map_metrics
  from omnistair.perception.recon_onnx import ASSETS
  from omnistair.recon.references import telea_inpaint

  raw, inv, gt, cells = real_frames
  r = ReconRunner(ASSETS / name, num_threads=1)
  assert r.params == params and r.cell_inputs == (("cell_offset",) if name == "egau.onnx" else ())
  training = json.loads(r.metadata["omnistair.training"])
  assert training["loss_terms"] == ["h", "e", "r", "s", "g"] and training["steps_done"] > 0
  out = r.run(raw, inv, cells)
  assert np.isfinite(out.height).all() and ((out.edge_prob >= 0) & (out.edge_prob <= 1)).all()
  net = map_metrics(out.height, gt)
  telea = map_metrics(telea_inpaint(raw, inv), gt)
  assert net["g_mse"] < telea["g_mse"] and net["e_mae"] < telea["e_mae"]


def test_default_runner_is_the_shipped_full_model():
  assert ReconRunner().path == SHIPPED_MODEL and SHIPPED_MODEL.stat().st_size < 15e6


def test_every_model_runs_on_the_rolling_map_as_configured():
  assert rolling_map_cfg(ReconRunner(), RollingMapCfg(tau=2.0)) == RollingMapCfg(tau=2.0)
  assert rolling_map_cfg(None, RollingMapCfg(tau=2.0)) == RollingMapCfg(tau=2.0)


@pytest.mark.parametrize("net_config,named", [({"cell_inputs": ["height_range"]}, "'height_range'"),
                                              ({"ceiling_margin": 0.03}, "'ray_ceiling'")])
def test_a_model_taking_a_cell_input_the_rolling_map_does_not_give_is_refused(tmp_path, exported, net_config,
                                                                              named):
  import onnx

  proto = onnx.load(str(exported[1]))
  for p in proto.metadata_props:
    if p.key == "omnistair.net_config":
      p.value = json.dumps({**json.loads(p.value), **net_config})
  path = tmp_path / "cells.onnx"
  onnx.save(proto, path)
  with pytest.raises(ReconModelError, match=f"takes the cell inputs \\[{named}\\], which the rolling map does not "
                                            r"give \(it gives \['cell_offset'\]\)"):
    ReconRunner(path)

"""Fixtures shared by the test layers."""

import pytest

from omnistair.recon.generate import GenerateConfig, generate_dataset


@pytest.fixture(scope="session")
def synthetic_data(tmp_path_factory):
  """A small dataset from the synthetic stand-in (exact heights + holes), for plumbing tests."""
  out = tmp_path_factory.mktemp("synthetic_data")
  generate_dataset(GenerateConfig(out=str(out), frames=200, frames_per_terrain=20, heldout_frames=40,
                                  shard_frames=64, workers=1, source="synthetic", seed=5), progress=False)
  return out


def _train_and_export(data, out, add_cell_inputs=None, **train_kw):
  """(checkpoint, ONNX file) in ``out`` of a network trained 2 steps (BN statistics away from init) on the
  dataset ``data`` (``train_kw``: further TrainConfig fields, e.g. ``net``); ``add_cell_inputs(frames)`` may
  first add per-cell arrays to every shard of ``data`` (rewritten in place)."""
  from omnistair.recon.dataset import read_shard, write_shard
  from omnistair.recon.export import export_onnx
  from omnistair.recon.train import TrainConfig, train

  for p in sorted(data.rglob("*.npz")) if add_cell_inputs else ():
    fr = read_shard(p)
    add_cell_inputs(fr)
    write_shard(p, fr)
  s = train(TrainConfig(data=str(data), out=str(out / "run"), steps=2, batch_size=8, warmup_steps=1,
                        eval_every=2, ckpt_every=2, val_frames=8, progress=False, threads=1, **train_kw))
  export_onnx(s["checkpoint"], out / "model.onnx")
  return s["checkpoint"], out / "model.onnx"


@pytest.fixture(scope="session")
def train_and_export():
  """:func:`_train_and_export`: a network trained 2 steps on a dataset, and its ONNX file."""
  return _train_and_export

import json
import math

import pytest
import torch

from omnistair.errors import UserError
from omnistair.recon.checkpoint import CheckpointError, load_checkpoint
from omnistair.recon.losses import LossConfig
from omnistair.recon.models import NetConfig, baseline_config, egau_config
from omnistair.recon.train import TrainConfig, train


def _cfg(data, out, net=None, **kw):
  """A 6-step run of a small network (egau_config(4) unless ``net`` is given; ``kw``: NetConfig fields of
  it, or TrainConfig fields)."""
  net_kw = {k: kw.pop(k) for k in ("max_cell_offset", "off_centre_input") if k in kw}
  base = dict(data=str(data), out=str(out), net=net or egau_config(4, **net_kw), steps=6, batch_size=8,
              eval_every=3, ckpt_every=3, warmup_steps=2, val_frames=16, progress=False, threads=1)
  base.update(kw)
  return TrainConfig(**base)


def _weights(path):
  _, ck = load_checkpoint(path)
  return ck["model"]


def test_same_seed_same_weights_and_resume_continues_exactly(synthetic_data, tmp_path):
  a = train(_cfg(synthetic_data, tmp_path / "a"))
  b = train(_cfg(synthetic_data, tmp_path / "b"))
  wa, wb = _weights(a["checkpoint"]), _weights(b["checkpoint"])
  assert all(torch.equal(wa[k], wb[k]) for k in wa)
  # stop after the first step (zero-minute budget), then resume to the end
  c1 = train(_cfg(synthetic_data, tmp_path / "c", max_minutes=0.0))
  assert c1["steps"] == 1 and c1["stopped_by_budget"]
  c2 = train(_cfg(synthetic_data, tmp_path / "c", resume=True))
  assert c2["steps"] == 6
  wc = _weights(c2["checkpoint"])
  assert all(torch.allclose(wa[k].float(), wc[k].float(), atol=1e-6) for k in wa)
  d = train(_cfg(synthetic_data, tmp_path / "d", seed=1))
  wd = _weights(d["checkpoint"])
  assert not all(torch.equal(wa[k], wd[k]) for k in wa)


def test_training_reduces_the_loss_and_logs(synthetic_data, tmp_path):
  from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

  s = train(_cfg(synthetic_data, tmp_path / "e", baseline_config(4), steps=60, lr=3e-3, eval_every=20,
                 loss=LossConfig(terms=("h", "e"))))
  _, ck = load_checkpoint(s["checkpoint"])
  hist = ck["history"]
  assert [h["step"] for h in hist] == [20, 40, 60] and all(math.isfinite(h["g_mse"]) for h in hist)
  assert any(p.name.startswith("events.out.tfevents") for p in (tmp_path / "e").iterdir())
  events = EventAccumulator(str(tmp_path / "e"))
  events.Reload()
  logged = events.Scalars("loss/total")
  assert [e.step for e in logged] == [1, 10, 20, 30, 40, 50, 60]
  # the mean training loss of the last three logged steps is below half that of the first two: over seeds
  # 0-29 on an AVX2 EPYC the ratio is 0.03-0.38 (seed 0: 0.08), so CPU rounding cannot flip it; a one-step
  # comparison of the validation error could (it reaches the synthetic data's floor within 20 steps)
  loss = [e.value for e in logged]
  assert sum(loss[-3:]) / 3 < 0.5 * sum(loss[:2]) / 2
  assert ck["loss_config"]["terms"] == ("h", "e") and ck["net_config"]["model"] == "baseline"


def test_bad_checkpoints_give_clear_errors(tmp_path):
  with pytest.raises(CheckpointError, match="not found"):
    load_checkpoint(tmp_path / "nope.pt")
  bad = tmp_path / "bad.pt"
  bad.write_bytes(b"\x00garbage")
  with pytest.raises(CheckpointError, match="corrupt"):
    load_checkpoint(bad)
  other = tmp_path / "other.pt"
  torch.save({"state_dict": {}}, other)
  with pytest.raises(CheckpointError, match="not an omnistair"):
    load_checkpoint(other)


def test_weight_average_by_hand():
  from omnistair.recon.checkpoint import WeightAverage

  lin = torch.nn.Linear(1, 1, bias=False)
  bn = torch.nn.BatchNorm1d(1)
  model = torch.nn.Sequential(lin, bn)
  with torch.no_grad():
    lin.weight.fill_(0.0)
  avg = WeightAverage(model, decay=0.5)
  with torch.no_grad():
    lin.weight.fill_(1.0)
    bn.num_batches_tracked.fill_(7)
  avg.update(model)  # decay min(0.5, 2/11) = 2/11: 0 * 2/11 + 1 * 9/11
  assert avg.state["0.weight"].item() == pytest.approx(9 / 11)
  assert avg.state["1.num_batches_tracked"].item() == 7
  with torch.no_grad():
    lin.weight.fill_(2.0)
  for _ in range(20):
    avg.update(model)
  # after 21 updates the decay is 0.5: the gap to 2 halves each step
  assert avg.state["0.weight"].item() == pytest.approx(2.0, abs=1e-4)


def test_weight_average_leaves_the_trained_weights_alone_and_loads_with_ema_suffix(synthetic_data, tmp_path):
  plain = train(_cfg(synthetic_data, tmp_path / "plain"))
  with_avg = train(_cfg(synthetic_data, tmp_path / "avg", ema_decay=0.9))
  wa, wb = _weights(plain["checkpoint"]), _weights(with_avg["checkpoint"])
  assert all(torch.equal(wa[k], wb[k]) for k in wa)
  model, ck = load_checkpoint(f"{with_avg['checkpoint']}#ema")
  assert ck["ema"]["updates"] == 6 and "ema" in ck["history"][-1]
  ema = model.state_dict()
  assert all(torch.equal(ema[k].cpu(), ck["ema"]["state"][k].cpu()) for k in ema)
  assert not all(torch.equal(ema[k], wb[k]) for k in wb if wb[k].dtype.is_floating_point)
  with pytest.raises(CheckpointError, match="no weight average"):
    load_checkpoint(f"{plain['checkpoint']}#ema")
  # stop after one step, resume: the same average as an uninterrupted run
  train(_cfg(synthetic_data, tmp_path / "r", ema_decay=0.9, max_minutes=0.0))
  r = train(_cfg(synthetic_data, tmp_path / "r", ema_decay=0.9, resume=True))
  _, ckr = load_checkpoint(r["checkpoint"])
  assert all(torch.allclose(ckr["ema"]["state"][k].float(), ck["ema"]["state"][k].float(), atol=1e-6)
             for k in ema)
  with pytest.raises(CheckpointError, match="kept no weight average"):
    train(_cfg(synthetic_data, tmp_path / "plain", ema_decay=0.9, resume=True, steps=8))


def _with_cell_offset(src, dst):
  """A copy of a dataset whose shards also hold a cell offset (the sign of raw - gt as an x offset)."""
  import shutil

  import numpy as np

  from omnistair.recon.dataset import read_shard, write_shard

  shutil.copytree(src, dst)
  for p in sorted(dst.rglob("*.npz")):
    fr = read_shard(p)
    off = np.zeros(fr.raw.shape + (2,), np.float32)
    off[..., 0] = np.where(fr.invalid, 0.0, 0.4 * np.sign(fr.raw - fr.gt))
    fr.cell_offset = off
    write_shard(p, fr)
  return dst


def test_training_a_network_that_takes_the_cell_offset(synthetic_data, tmp_path):
  from omnistair.recon.dataset import DatasetError, load_split
  from omnistair.recon.evaluate import checkpoint_predictor
  from omnistair.recon.export import export_onnx

  with pytest.raises(DatasetError, match="the data has no cell_offset, which this network takes"):
    train(_cfg(synthetic_data, tmp_path / "a", max_cell_offset=0.25))
  data = _with_cell_offset(synthetic_data, tmp_path / "ci")
  fr = load_split(data, "test")
  assert set(fr.cell_inputs()) == {"cell_offset"}
  s = train(_cfg(data, tmp_path / "b", max_cell_offset=0.25, off_centre_input=True))
  model, ck = load_checkpoint(s["checkpoint"])
  assert ck["net_config"]["max_cell_offset"] == 0.25 and model.encoder.blocks[0][0].in_channels == 3
  pred, _ = checkpoint_predictor(s["checkpoint"])
  h1 = pred(fr.raw, fr.invalid, fr.cell_inputs())[0]
  h2 = pred(fr.raw, fr.invalid, {"cell_offset": 0 * fr.cell_offset})[0]
  assert h1.shape == fr.raw.shape and not (h1 == h2).all()
  with pytest.raises(ValueError, match="takes the cell input 'cell_offset'"):
    pred(fr.raw, fr.invalid)
  export_onnx(s["checkpoint"], tmp_path / "m.onnx")  # the ONNX file takes it as a named input (parity:
  # tests/perception)
  from omnistair.perception.recon_onnx import ReconRunner
  assert ReconRunner(tmp_path / "m.onnx").cell_inputs == ("cell_offset",)
  # a plain network trained on the same data ignores it
  p = train(_cfg(data, tmp_path / "c"))
  plain, _ = checkpoint_predictor(p["checkpoint"])
  assert (plain(fr.raw, fr.invalid, fr.cell_inputs())[0] == plain(fr.raw, fr.invalid)[0]).all()


def test_each_model_has_its_widths_unless_given():
  assert NetConfig().encoder_channels == NetConfig().decoder_channels == (26, 52, 104, 208)
  base = NetConfig(model="baseline")
  assert base.encoder_channels == (30, 60, 120, 240) and base.head_channels == 30  # heads at full width
  assert NetConfig(model="egau_light").decoder_channels == (16, 32, 64, 128)
  wide_top = NetConfig(encoder_channels=(16, 32, 96, 224), decoder_channels=(32, 32, 96, 224))
  assert wide_top.encoder_channels == (16, 32, 96, 224) and wide_top.decoder_channels == (32, 32, 96, 224)
  assert baseline_config(8).head_channels == 8 and NetConfig(model="baseline", head_channels=12).head_channels == 12


@pytest.mark.parametrize("make,message", [
  (lambda: NetConfig(model="unet3d"), "model must be one of"),
  (lambda: NetConfig(encoder_channels=(16, 0, 96, 224)), "encoder_channels must be positive integer widths"),
  (lambda: NetConfig(encoder_channels=(16, 32, 96, 224), decoder_channels=(16, 32, 96)), "one width per level"),
  (lambda: NetConfig(max_cell_offset=0.0), "max_cell_offset must be a positive number"),
  (lambda: NetConfig(off_centre_input=True), "off_centre_input needs max_cell_offset"),
  (lambda: LossConfig(terms=("h", "x")), "loss terms must be distinct members of h,e,r,s,g"),
  (lambda: LossConfig(terms=("h,h",)), "loss terms must be distinct"),
  (lambda: LossConfig(lambda_g=-1.0), "lambda_g must be >= 0"),
  (lambda: LossConfig(height_unit=0.0), "height_unit must be > 0"),
  (lambda: LossConfig(support_radius=-1), "support_radius must be >= 0"),
  (lambda: TrainConfig(data=" , "), "data names no dataset directory"),
  (lambda: TrainConfig(data="d", steps=0), "steps must be >= 1"),
  (lambda: TrainConfig(data="d", batch_size=0), "batch_size must be >= 1"),
  (lambda: TrainConfig(data="d", lr=0.0), "lr must be > 0"),
  (lambda: TrainConfig(data="d", max_minutes=-1.0), "max_minutes must be >= 0"),
  (lambda: TrainConfig(data="d", ema_decay=1.0), r"ema_decay must lie in \(0, 1\)"),
  (lambda: TrainConfig(data="d", device="gpu"), "device must be auto, cpu, cuda or cuda:N"),
])
def test_configs_refuse_values_they_cannot_use(make, message):
  with pytest.raises(UserError, match=message):
    make()


def test_loss_terms_may_be_given_comma_separated_and_the_run_dir_names_model_and_terms():
  assert LossConfig(terms=("h, e,g",)).terms == ("h", "e", "g") == LossConfig(terms=("h", "e", "g")).terms
  cfg = TrainConfig(data="d", net=NetConfig(model="baseline"), loss=LossConfig(terms=("h,e",)))
  assert str(cfg.run_dir) == "runs/recon/baseline_he" and str(TrainConfig(data="d", out="x").run_dir) == "x"


def test_the_onnx_file_records_the_whole_training_config_with_relative_paths(synthetic_data, tmp_path, monkeypatch):
  from omnistair.recon.export import onnx_metadata, relative_paths

  monkeypatch.chdir(tmp_path)
  assert relative_paths(f"{tmp_path / 'a'},b,/elsewhere/c") == "a,b,/elsewhere/c"
  s = train(_cfg(synthetic_data, tmp_path / "run", ema_decay=0.9,
                 loss=LossConfig(support_radius=1)))
  model, ck = load_checkpoint(s["checkpoint"])
  training = json.loads(onnx_metadata(model, ck)["omnistair.training"])
  assert training["out"] == "run" and training["data"] == relative_paths(str(synthetic_data))
  assert training["loss"]["support_radius"] == 1 and training["ema_decay"] == 0.9
  assert training["net"]["encoder_channels"] == [4, 8, 16, 32] and training["steps"] == 6
  assert training["steps_done"] == 6 and training["train_frames"] == s["train_frames"] > 0

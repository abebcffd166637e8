import json

import pytest
import torch

from omnistair.recon.losses import LossConfig
from omnistair.recon.train import CheckpointError, TrainConfig, load_checkpoint, train


def _cfg(data, out, **kw):
  base = dict(data=str(data), out=str(out), width=4, steps=6, batch_size=8, eval_every=3, ckpt_every=3,
              warmup_steps=2, val_frames=16, progress=False, threads=1)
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
  s = train(_cfg(synthetic_data, tmp_path / "e", steps=40, model="baseline", lr=3e-3, eval_every=20,
                 loss=LossConfig(terms=("h", "e"))))
  _, ck = load_checkpoint(s["checkpoint"])
  hist = ck["history"]
  assert [h["step"] for h in hist] == [20, 40]
  assert hist[-1]["g_mse"] < hist[0]["g_mse"]
  assert any(p.name.startswith("events.out.tfevents") for p in (tmp_path / "e").iterdir())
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

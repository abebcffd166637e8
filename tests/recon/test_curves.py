"""Validation curves read back from hand-made checkpoint histories, and through the CLI."""

import json

import pytest
import torch

from omnistair.cli.main import main
from omnistair.recon.curves import curve_rows, curves_markdown, validation_curve
from omnistair.recon.checkpoint import CKPT_FORMAT, CheckpointError


def _scores(e_mae: float) -> dict:
  return {"coverage": 1.0, "g_mse": 1e-4, "e_mae": e_mae, "f_mae": 2e-3, "f_rgh": 3e-2}


def _run(tmp_path, name: str, e_mae: dict[int, float], ema_shift: float = 0.0) -> str:
  """A checkpoint whose history scores E-MAE ``e_mae[step]`` (the weight average ``ema_shift`` lower)."""
  history = [{"step": s, **_scores(v), "ema": _scores(v - ema_shift)} for s, v in e_mae.items()]
  path = tmp_path / name / "last.pt"
  path.parent.mkdir()
  torch.save({"format": CKPT_FORMAT, "history": history, "ema": {"state": {}}}, path)
  return str(path)


def test_a_curve_holds_the_trained_weights_or_the_weight_averages_scores(tmp_path):
  path = _run(tmp_path, "a", {250: 0.05, 500: 0.04}, ema_shift=0.01)
  assert validation_curve(path)[500]["e_mae"] == pytest.approx(0.04)
  assert validation_curve(path + "#ema")[500]["e_mae"] == pytest.approx(0.03)
  assert set(validation_curve(path)[250]) == {"g_mse", "e_mae", "f_mae", "f_rgh"}


def test_runs_are_laid_out_on_common_steps_against_the_first(tmp_path):
  a = validation_curve(_run(tmp_path, "a", {1000: 0.04, 1500: 0.035, 2000: 0.03}))
  b = validation_curve(_run(tmp_path, "b", {1000: 0.036, 2000: 0.024, 2500: 0.022, 3000: 0.02}))
  assert curve_rows({"a": a, "b": b}, 1000) == [1000, 2000, 3000]
  assert curve_rows({"a": a}, 500) == [1000, 1500, 2000]
  text = curves_markdown({"a": a, "b": b}, 1000)
  assert "**E-MAE (x1e-2)**" in text
  e_table = text.split("**E-MAE (x1e-2)**")[1].split("**")[0]
  assert "| 2000 | 3.00 | 2.40 (-20.0 %) |" in e_table
  assert "| 1000 | 4.00 | 3.60 (-10.0 %) |" in e_table
  assert "| 3000 | - | 2.00 |" in e_table  # the first run stopped at 2000: no change to give
  with pytest.raises(ValueError, match="every must be >= 1"):
    curve_rows({"a": a}, 0)


def test_bad_checkpoints_name_the_problem(tmp_path):
  with pytest.raises(CheckpointError, match="checkpoint not found"):
    validation_curve(str(tmp_path / "none.pt"))
  empty = tmp_path / "empty.pt"
  torch.save({"format": CKPT_FORMAT, "history": []}, empty)
  with pytest.raises(CheckpointError, match="holds no validation history"):
    validation_curve(str(empty))
  with pytest.raises(CheckpointError, match="no weight average"):
    validation_curve(str(empty) + "#ema")
  no_ema_scores = tmp_path / "plain.pt"
  torch.save({"format": CKPT_FORMAT, "history": [{"step": 250, **_scores(0.05)}], "ema": {"state": {}}}, no_ema_scores)
  with pytest.raises(CheckpointError, match="step 250 has no weight-average scores"):
    validation_curve(str(no_ema_scores) + "#ema")


def test_the_cli_prints_the_curves_and_refuses_bad_input(tmp_path, capsys):
  a = _run(tmp_path, "a", {1000: 0.04})
  b = _run(tmp_path, "b", {1000: 0.03})
  assert main(["recon", "curves", "--checkpoints", f"{a},{b}", "--labels", "base,egau"]) == 0
  assert "| 1000 | 4.00 | 3.00 (-25.0 %) |" in capsys.readouterr().out
  assert main(["recon", "curves", "--checkpoints", f"{a}#ema", "--json"]) == 0
  assert json.loads(capsys.readouterr().out)[f"{a}#ema"]["1000"]["e_mae"] == pytest.approx(0.04)
  assert main(["recon", "curves", "--checkpoints", f"{a},{b}", "--labels", "x,x"]) == 2
  assert "distinct labels" in capsys.readouterr().err
  assert main(["recon", "curves", "--checkpoints", str(tmp_path / "none.pt")]) == 2
  assert "checkpoint not found" in capsys.readouterr().err
  assert main(["recon", "curves", "--checkpoints", a, "--every", "0"]) == 2
  assert "every must be >= 1" in capsys.readouterr().err

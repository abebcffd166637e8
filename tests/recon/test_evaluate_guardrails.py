"""`recon eval --guardrails`: the ONNX model scored inside the onboard guardrails, their counts per split."""

import json

import numpy as np

from omnistair.cli.main import main
from omnistair.perception.guardrails import GuardrailCfg
from omnistair.perception.recon_onnx import SHIPPED_LIGHT_MODEL, ReconRunner
from omnistair.recon.dataset import load_split
from omnistair.recon.evaluate import evaluate, onnx_predictor
from contract_checks import one_error_line, strict_json


def test_guarded_predictor_is_run_guarded_and_records_its_counts(synthetic_data):
  pred, info = onnx_predictor(SHIPPED_LIGHT_MODEL, guardrails=True)  # synthetic frames have no cell offsets
  assert info["guardrails"] is True
  fr = load_split(synthetic_data, "heldout")
  h, e = pred(fr.raw, fr.invalid, fr.cell_inputs())
  g = ReconRunner(SHIPPED_LIGHT_MODEL).run_guarded(fr.raw, fr.invalid, fr.cell_inputs())
  np.testing.assert_allclose(h, g.height, atol=1e-5)
  assert pred.last_counts == {"frames": len(fr), "outliers": int(g.outliers.sum()), "clamped": int(g.clamped.sum()),
                              "clamped_unmeasured": 0, "fallback": int(g.fallback.sum())}
  assert pred.last_counts["clamped"] > 0  # the synthetic maps are exact: any correction of a measured cell is clamped
  res = evaluate(pred, str(synthetic_data), ("heldout",), references=False, breakdowns=False)
  assert res["heldout"]["guardrails"] == pred.last_counts
  bare, _ = onnx_predictor(SHIPPED_LIGHT_MODEL)
  assert "guardrails" not in evaluate(bare, str(synthetic_data), ("heldout",), references=False)["heldout"]
  off, info = onnx_predictor(SHIPPED_LIGHT_MODEL, guardrails=GuardrailCfg(enabled=False))
  assert info["guardrails"] is False and np.array_equal(off(fr.raw, fr.invalid)[0], bare(fr.raw, fr.invalid)[0])


def test_recon_eval_guardrails_flag_json(synthetic_data, capsys):
  args = ["recon", "eval", "--data", str(synthetic_data), "--split", "heldout", "--onnx", str(SHIPPED_LIGHT_MODEL)]
  assert main(args + ["--guardrails", "--json"]) == 0
  doc = strict_json(capsys.readouterr().out)
  assert doc["model"]["guardrails"] is True
  counts = doc["results"]["heldout"]["guardrails"]
  assert set(counts) == {"frames", "outliers", "clamped", "clamped_unmeasured", "fallback"}
  assert all(isinstance(v, int) for v in counts.values())
  assert main(args + ["--no-guardrails", "--json"]) == 0
  doc = json.loads(capsys.readouterr().out)
  assert doc["model"]["guardrails"] is False and "guardrails" not in doc["results"]["heldout"]


def test_recon_eval_guardrails_needs_an_onnx_model(synthetic_data, tmp_path, capsys):
  rc = main(["recon", "eval", "--data", str(synthetic_data), "--checkpoint", str(tmp_path / "x.pt"), "--guardrails"])
  assert rc == 2
  one_error_line(capsys.readouterr().err, "recon eval", "--guardrails runs an ONNX model", "--checkpoint")

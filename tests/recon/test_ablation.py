import dataclasses
import math
from pathlib import Path

import pytest

from omnistair.recon.ablation import (BASELINE, FULL, AblationConfig, ablation_markdown, full_vs_baseline, mean_std,
                                      row_loss, run_ablation, run_dir, summarize)
from omnistair.recon.checkpoint import load_checkpoint

SMALL = dict(eval_every=2, ckpt_every=2, warmup_steps=1, val_frames=8)
TINY = dict(encoder_channels=(4, 8, 16, 32))


def test_mean_and_sample_std_by_hand():
  m, s = mean_std([1.0, 3.0])
  assert m == 2.0 and math.isclose(s, math.sqrt(2.0))  # ((1-2)^2 + (3-2)^2) / (2-1) = 2
  assert mean_std([5.0]) == (5.0, None)
  per_seed = {"A": {0: {"g_mse": 1.0, "e_mae": 2.0, "f_mae": 3.0, "f_rgh": 4.0},
                    1: {"g_mse": 3.0, "e_mae": 2.0, "f_mae": 5.0, "f_rgh": 4.0}}}
  out = summarize(per_seed)["A"]
  assert out["n"] == 2 and out["mean"] == {"g_mse": 2.0, "e_mae": 2.0, "f_mae": 4.0, "f_rgh": 4.0}
  assert out["std"]["e_mae"] == 0.0 and math.isclose(out["std"]["f_mae"], math.sqrt(2.0))


def test_full_vs_baseline_by_hand():
  base = {"g_mse": 2.0, "e_mae": 1.0, "f_mae": 5.0, "f_rgh": 2.0}
  r = full_vs_baseline(base, {"g_mse": 1.0, "e_mae": 0.7, "f_mae": 6.0, "f_rgh": 1.0})
  assert not r["beats_on_all_four"] and r["beats_on"] == ["g_mse", "e_mae", "f_rgh"]
  assert math.isclose(r["e_mae_reduction"], 0.3)
  assert r["at_or_below_paper"]["g_mse"] and not r["at_or_below_paper"]["f_mae"]  # paper: 1.23, 4.24


def test_run_dirs_keep_the_single_seed_layout(tmp_path):
  assert run_dir(tmp_path, "egau", ("h", "e"), 0) == tmp_path / "egau_he"
  assert run_dir(tmp_path, "egau", ("h", "e"), 2) == tmp_path / "egau_he_seed2"


def test_unknown_row_or_no_seed_is_a_clear_error(tmp_path):
  with pytest.raises(ValueError, match="unknown ablation rows"):
    run_ablation(AblationConfig(data=str(tmp_path), rows=("EGAU +Lq",)))
  with pytest.raises(ValueError, match="seeds"):
    run_ablation(AblationConfig(data=str(tmp_path), seeds=()))


def test_two_rows_two_seeds_train_once_then_reuse(synthetic_data, tmp_path):
  cfg = AblationConfig(data=str(synthetic_data), out=str(tmp_path), steps=2, batch_size=4, seeds=(0, 1),
                       rows=(BASELINE, FULL), progress=False, threads=1, train_kwargs=SMALL, net_kwargs=TINY)
  rep = run_ablation(cfg)
  assert [(r["label"], r["seed"]) for r in rep["rows"]] == [(BASELINE, 0), (BASELINE, 1), (FULL, 0), (FULL, 1)]
  summ = rep["summary"]["test"]
  assert set(summ) == {BASELINE, FULL} and summ[FULL]["n"] == 2
  # the mean is the mean of the two seeds' rows (the synthetic test split is a slope: no edges; the
  # held-out split is stairs)
  g = [r["test"]["g_mse"] for r in rep["rows"] if r["label"] == FULL]
  assert math.isclose(summ[FULL]["mean"]["g_mse"], sum(g) / 2)
  e = [r["heldout"]["e_mae"] for r in rep["rows"] if r["label"] == FULL]
  assert math.isfinite(e[0]) and math.isclose(rep["summary"]["heldout"][FULL]["mean"]["e_mae"], sum(e) / 2)
  assert set(rep["full_vs_baseline"]["per_seed"]) == {"0", "1"}
  boot = rep["full_vs_baseline"]["per_seed"]["1"]["terrain_bootstrap"]
  g = [r["test"]["g_mse"] for r in rep["rows"] if r["seed"] == 1]  # Baseline, full (Table II units)
  assert boot["reference"] == BASELINE and boot["groups"] >= 1
  assert math.isclose(boot["metrics"][BASELINE]["g_mse"] / 1e-4, g[0], rel_tol=1e-9)  # same frames, same pooling
  assert math.isclose(boot["against_reference"][FULL]["g_mse"]["relative"], g[1] / g[0] - 1.0, rel_tol=1e-9)
  md = ablation_markdown(rep)
  assert "+-" in md and "seeds 0, 1" in md and "seed 1:" in md and "terrain-bootstrap intervals" in md
  assert "| EGAU +Lr | x |  |  | 1.54 |" in md  # the paper's rows keep their loss marks
  ck = tmp_path / "egau_hersg_seed1" / "last.pt"
  before = ck.stat().st_mtime_ns
  again = run_ablation(cfg)  # finished runs are evaluated, not retrained
  assert ck.stat().st_mtime_ns == before
  assert again["summary"]["test"][FULL]["mean"]["g_mse"] == summ[FULL]["mean"]["g_mse"]


def test_two_training_sets_score_on_the_first_and_are_not_mixed_up_with_one(synthetic_data, tmp_path):
  one = AblationConfig(data=str(synthetic_data), out=str(tmp_path), steps=2, batch_size=4, rows=(BASELINE,),
                       progress=False, threads=1, train_kwargs=SMALL, net_kwargs=TINY)
  rep1 = run_ablation(one)
  ck = tmp_path / "baseline_he" / "last.pt"
  before = ck.stat().st_mtime_ns
  two = dataclasses.replace(one, data=f"{synthetic_data},{synthetic_data}")
  rep2 = run_ablation(two)
  assert ck.stat().st_mtime_ns != before  # trained on other data: retrained, not reused
  assert rep2["eval_data"] == str(synthetic_data) and rep1["eval_data"] == str(synthetic_data)
  assert rep2["rows"][0]["train_frames"] == 2 * rep1["rows"][0]["train_frames"]


def test_support_radius_only_changes_rows_with_structure_terms():
  assert row_loss(("h", "e"), 1).support_radius is None
  assert row_loss(("h", "e", "r"), 1).support_radius == 1
  assert run_dir("o", "baseline", ("h", "e"), 0, 1) == Path("o") / "baseline_he"
  assert run_dir("o", "egau", ("h", "e", "r", "s", "g"), 1, 2) == Path("o") / "egau_hersg_sup2_seed1"


def test_support_restricted_full_row_trains_apart_and_baseline_is_reused(synthetic_data, tmp_path):
  plain = AblationConfig(data=str(synthetic_data), out=str(tmp_path), steps=2, batch_size=4, rows=(BASELINE, FULL),
                         progress=False, threads=1, train_kwargs=SMALL, net_kwargs=TINY)
  run_ablation(plain)
  base_ck, full_ck = tmp_path / "baseline_he" / "last.pt", tmp_path / "egau_hersg" / "last.pt"
  before = base_ck.stat().st_mtime_ns, full_ck.stat().st_mtime_ns
  rep = run_ablation(dataclasses.replace(plain, support_radius=1))
  assert (base_ck.stat().st_mtime_ns, full_ck.stat().st_mtime_ns) == before
  assert [r["run"] for r in rep["rows"]] == [str(tmp_path / "baseline_he"), str(tmp_path / "egau_hersg_sup1")]
  _, ck = load_checkpoint(tmp_path / "egau_hersg_sup1" / "last.pt")
  assert ck["loss_config"]["support_radius"] == 1
  assert "within 1 cells of a measurement" in ablation_markdown(rep)


def test_ema_weights_are_scored_when_asked(synthetic_data, tmp_path):
  from omnistair.recon.evaluate import checkpoint_predictor, evaluate

  with pytest.raises(ValueError, match="needs ema_decay"):
    run_ablation(AblationConfig(data=str(synthetic_data), weights="ema"))
  with pytest.raises(ValueError, match="weights must be"):
    run_ablation(AblationConfig(data=str(synthetic_data), weights="swa"))
  cfg = AblationConfig(data=str(synthetic_data), out=str(tmp_path), steps=3, batch_size=4, rows=(BASELINE,),
                       progress=False, threads=1, ema_decay=0.5, weights="ema", train_kwargs=SMALL, net_kwargs=TINY)
  rep = run_ablation(cfg)
  ck = tmp_path / "baseline_he" / "last.pt"
  pred, _ = checkpoint_predictor(f"{ck}#ema")
  want = evaluate(pred, str(synthetic_data), ("test",), name="x", references=False, breakdowns=False)
  assert math.isclose(rep["rows"][0]["test"]["g_mse"], want["test"]["table2"]["x"]["g_mse"])
  raw, _ = checkpoint_predictor(ck)
  plain = evaluate(raw, str(synthetic_data), ("test",), name="x", references=False, breakdowns=False)
  assert rep["rows"][0]["test"]["g_mse"] != plain["test"]["table2"]["x"]["g_mse"]
  assert "weight average, decay 0.5" in ablation_markdown(rep)

"""The `omnistair` command: routing, bench JSON keys, the demo's outputs."""

import json
import subprocess
import sys

import pytest

from omnistair.cli.main import COMMANDS, main, resolve


def run(*args, timeout=600):
  r = subprocess.run([sys.executable, "-m", "omnistair.cli.main", *args], capture_output=True, text=True,
                     timeout=timeout)
  assert r.returncode == 0, r.stderr[-3000:]
  return r.stdout


def test_routing_and_unknown_commands(capsys):
  assert resolve(["bench", "mapping", "--json"]) == ("bench mapping", ["--json"])
  assert resolve(["demo", "--out", "x"]) == ("demo", ["--out", "x"])
  assert main(["nope"]) == 2
  assert "unknown command" in capsys.readouterr().err
  assert all(":" in target for target, _ in COMMANDS.values())


def test_bench_mapping_json_keys():
  doc = json.loads(run("bench", "mapping", "--frames", "4", "--json"))
  for k in ("fusion_ms_median", "fusion_ms_p99", "extract_ms_median", "extract_ms_p99", "points_per_s",
            "memory_mb", "baseline_fusion_ms_median", "baseline_extract_ms_median"):
    assert doc[k] > 0, k
  assert doc["frames"] == 4


@pytest.mark.slow
def test_demo_writes_figures_and_metrics(tmp_path):
  out = run("demo", "--out", str(tmp_path), "--no-reconstruct")
  assert "forward_ascent" in out
  names = {p.name for p in tmp_path.iterdir()}
  assert "timeline.png" in names and "metrics.json" in names
  assert sum(n.startswith("phase_") for n in names) == 7
  m = json.loads((tmp_path / "metrics.json").read_text())
  ph = m["phases"]["00_forward_ascent"]
  assert ph["frames"] > 100
  assert 0.3 < ph["rolling_map"]["coverage"] <= 1.0
  assert ph["rolling_map"]["f_mae"] < 0.02  # centimetre-level flat error on the raw map
  assert m["latency_ms"]["extraction"]["median"] > 0  # recorded; its size is the machine's (bench mapping)


def test_ablation_rejects_bad_seeds_and_rows(tmp_path, capsys):
  assert main(["recon", "ablation", "--data", str(tmp_path), "--seeds", "0,x"]) == 2
  assert "--seeds must be comma-separated integers" in capsys.readouterr().err
  assert main(["recon", "ablation", "--data", str(tmp_path), "--rows", "Baseline,EGAU +Lq"]) == 2
  assert "unknown ablation rows" in capsys.readouterr().err


def test_partial_ablation_reports_do_not_overwrite_the_full_one():
  from omnistair.cli.recon.ablation import report_stem
  from omnistair.recon.ablation import ABLATION_ROWS

  every = tuple(r[0] for r in ABLATION_ROWS)
  assert report_stem((0,), every) == "ablation"
  assert report_stem((0, 1), every) == "ablation_seeds0-1"
  assert report_stem((0, 1), (every[0], every[-1])) == "ablation_seeds0-1_2rows"
  assert report_stem((0,), (every[-1],), support_radius=1) == "ablation_1rows_sup1"
  assert report_stem((0,), (every[-1],), support_radius=1, weights="ema") == "ablation_1rows_sup1_ema"


@pytest.mark.parametrize("flags,message", [
  (["--support-radius", "-1"], "support_radius must be >= 0"),
  (["--ema-decay", "1.5"], "ema_decay must lie in (0, 1)"),
  (["--max-cell-offset", "0"], "max_cell_offset must be a positive number of cells"),
  (["--off-centre-input"], "off_centre_input needs max_cell_offset"),
  (["--losses", "h,q"], "loss terms must be distinct members of h,e,r,s,g; got 'h,q'"),
  (["--steps", "0"], "steps must be >= 1"),
])
def test_recon_train_refuses_a_bad_value_in_one_line_before_writing_anything(tmp_path, capsys, flags, message):
  out = tmp_path / "run"
  assert main(["recon", "train", "--data", str(tmp_path), "--out", str(out), *flags]) == 2
  err = capsys.readouterr().err
  assert err.startswith(f"omnistair recon train: error: {message}") and err.count("\n") == 1 and not out.exists()


def test_recon_train_takes_the_documented_flags(tmp_path, monkeypatch):
  import omnistair.recon.train as recon_train

  got = []
  monkeypatch.setattr(recon_train, "train", lambda cfg: got.append(cfg) or {"run": cfg.out})
  flags = ["--data", "A,B", "--model", "egau", "--losses", "h,e,r,s,g", "--support-radius", "1", "--ema-decay",
           "0.999", "--steps", "12000", "--max-cell-offset", "0.25", "--off-centre-input", "--seed", "0", "--out",
           str(tmp_path / "run"), "--threads", "1", "--lambda-g", "4"]
  assert main(["recon", "train", *flags]) == 0
  cfg = got[0]
  assert (cfg.data, cfg.steps, cfg.ema_decay, cfg.seed, cfg.threads) == ("A,B", 12000, 0.999, 0, 1)
  assert cfg.loss.terms == ("h", "e", "r", "s", "g") and cfg.loss.support_radius == 1 and cfg.loss.lambda_g == 4.0
  assert cfg.net.model == "egau" and cfg.net.max_cell_offset == 0.25 and cfg.net.off_centre_input
  assert main(["recon", "train", "--data", "A", "--model", "baseline", "--losses", "h", "e"]) == 0
  assert got[1].net.encoder_channels == (30, 60, 120, 240) and got[1].loss.terms == ("h", "e")


def test_data_generate_rejects_an_unknown_cell_statistic(tmp_path, capsys):
  assert main(["data", "generate", "--out", str(tmp_path / "d"), "--frames", "10", "--cell-statistic", "mean"]) == 2
  assert "cell_statistic must be one of" in capsys.readouterr().err
  assert not (tmp_path / "d").exists()


def test_data_generate_rejects_a_non_positive_warmup(tmp_path, capsys):
  assert main(["data", "generate", "--out", str(tmp_path / "d"), "--frames", "10", "--warmup", "0"]) == 2
  assert "warmup must be a positive number of seconds" in capsys.readouterr().err
  assert not (tmp_path / "d").exists()


def test_recon_eval_prints_the_edge_class_and_region_tables(synthetic_data, capsys):
  from omnistair.perception.recon_onnx import SHIPPED_LIGHT_MODEL

  # the synthetic frames have no cell offsets, which the shipped full model takes; the light model does not
  assert main(["recon", "eval", "--data", str(synthetic_data), "--split", "heldout",
               "--onnx", str(SHIPPED_LIGHT_MODEL)]) == 0
  out = capsys.readouterr().out
  assert "heldout: egau E-MAE per edge class" in out and "heldout: egau G-MSE per region" in out
  assert all(f"| {k} |" in out for k in ("ascending-upper-measured", "descending-lower-unmeasured",
                                         "flat-unmeasured", "sloped-measured"))


def test_bench_recon_json_keys_and_shipped_variants():
  from omnistair.perception.recon_onnx import SHIPPED_INT8_MODEL, SHIPPED_LIGHT_MODEL

  doc = json.loads(run("bench", "recon", "--iters", "5", "--warmup", "1", "--json"))
  shipped = [k for k, p in (("light", SHIPPED_LIGHT_MODEL), ("int8", SHIPPED_INT8_MODEL)) if p.exists()]
  for r in [doc] + [doc[k] for k in shipped]:
    for k in ("latency_ms_median_1thread", "latency_ms_p99_1thread", "latency_ms_median_allthreads"):
      assert r[k] > 0, k
    assert r["meets_target_1thread"] == (r["latency_ms_median_1thread"] <= r["target_ms"])
    assert r["params"] > 1_000_000
    # the shipped files are padded: more multiply-adds than the trained widths' (2.79 M params: 95.3 M)
    assert r["channel_multiple"] == 16 and r["conv_macs"] > 30e6
    assert abs(r["gmacs_per_s_1thread"] - r["conv_macs"] / r["latency_ms_median_1thread"] / 1e6) < 1e-6
  assert doc["conv_macs"] > 95_291_664
  assert set(shipped) <= set(doc)


def test_recon_profile_cli_json_and_a_missing_file(capsys, tmp_path):
  from omnistair.perception.recon_onnx import SHIPPED_LIGHT_MODEL

  assert main(["recon", "profile", "--onnx", str(SHIPPED_LIGHT_MODEL), "--runs", "3", "--warmup", "1",
               "--json"]) == 0
  doc = json.loads(capsys.readouterr().out)
  assert {"model", "runs", "run_us_median", "ops_us_per_run", "conv_levels"} <= doc.keys()
  assert main(["recon", "profile", "--onnx", str(tmp_path / "none.onnx")]) == 2
  assert "not found" in capsys.readouterr().err

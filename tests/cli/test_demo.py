"""`omnistair demo`: the summary on the same cells and within 80 columns, strict metrics.json, figures
that say what they show and which model made them, and the errors of files the user gave."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image
from rich.console import Console

from omnistair.cli.demo import TABLE_LEGEND, summary_tables
from omnistair.perception.recon_onnx import SHIPPED_MODEL
from omnistair.viz import MACHINE_KEY, MODEL_KEY, MODEL_SHA256_KEY, file_sha256
from small_course import SMALL_COURSE



def _demo(*args, timeout=600):
  return subprocess.run([sys.executable, "-m", "omnistair.cli.main", "demo", *args], capture_output=True,
                        text=True, timeout=timeout)


def _strict(text: str):
  def no_constant(name):
    raise ValueError(f"non-JSON constant {name}")

  return json.loads(text, parse_constant=no_constant)


def _metrics(coverage, g_mse, e_mae, f_mae):
  return {"coverage": coverage, "g_mse": g_mse, "e_mae": e_mae, "f_mae": f_mae, "f_rgh": 0.1}


DEMO_PHASES = ("00_forward_ascent", "01_in_place", "02_turning", "03_backward_descent", "04_turning_back",
               "05_lateral_ascent", "06_forward_descent")
"""The demo route's phases (03_backward_descent is the longest name)."""


def _phases():
  nan = float("nan")
  out = {}
  for i, name in enumerate(DEMO_PHASES):
    out[name] = {"frames": 231, "rolling_map": _metrics(0.74, 45.7e-4, 7.44e-2, 5.45e-3),
                 "baseline": _metrics(0.37, 58.82e-4, nan if i == 1 else 8.13e-2, 6.95e-3),
                 "egau": _metrics(1.0, 174.04e-4, None, 15.16e-3),
                 "egau_on_raw_valid": _metrics(0.74, 1234.5e-4, 4.95e-2, 4.17e-3)}
  return out


def test_table_cells_take_at_most_five_characters():
  from omnistair.cli.demo import _cell

  assert [_cell(x) for x in (0.004, 7.444, 9.996, 45.7, 99.96, 174.04, 99999.0)] == \
         ["0.00", "7.44", "10.0", "45.7", "100", "174", "99999"]
  assert _cell(float("nan")) == _cell(None) == _cell(float("inf")) == "-"
  assert _cell(45.7e-4, 1e-4) == "45.7"


@pytest.mark.parametrize("with_baseline,with_recon", [(True, True), (True, False), (False, True), (False, False)])
def test_summary_fits_80_columns_without_cutting_a_cell(with_baseline, with_recon):
  c = Console(width=80, record=True, file=open("/dev/null", "w"))
  for t in summary_tables(_phases(), with_baseline, with_recon):
    c.print(t)
  text = c.export_text()
  lines = text.splitlines()
  assert "…" not in text and max(len(line) for line in lines) <= 80
  # One line per phase and per table, each value whole: nothing folded onto a second line.
  for name in DEMO_PHASES:
    rows = [line for line in lines if line.strip().startswith(name)]
    assert len(rows) == 1 + (with_baseline or with_recon), name
    assert "45.7" in rows[0] and "7.44" in rows[0]
    assert ("1234" in rows[0]) == with_recon
  assert ("58.8" in text) == with_baseline and ("174" in text) == with_recon


def test_summary_puts_egau_on_the_raw_cells_beside_the_raw_map():
  """The first table's EGAU columns are egau_on_raw_valid (same cells), the second's egau (all cells)."""
  c = Console(width=80, record=True, file=open("/dev/null", "w"))
  same, other = summary_tables(_phases(), True, True)
  c.print(same)
  first = c.export_text()
  c.print(other)
  second = c.export_text()
  assert "the raw map's valid cells" in first and "1234" in first and "174" not in first
  assert "all" in second and "174" in second and "1234" not in second
  assert "base" in second and "58.8" in second
  row = [line for line in second.splitlines() if line.strip().startswith("01_in_place")][0]
  assert row.split()[1:] == ["174", "-", "15.2", "0.37", "58.8", "-", "6.95"]  # '-': no edge cells
  for words in ("same cells", "all cells", "own valid cells", "pools all cells"):
    assert words in " ".join(TABLE_LEGEND.split())


def test_a_recon_model_the_user_named_that_is_missing_is_an_error(tmp_path):
  r = _demo("--out", str(tmp_path / "out"), "--recon-model", "/nonexistent.onnx", timeout=120)
  assert r.returncode == 2, r.stderr[-2000:]
  lines = r.stderr.strip().splitlines()
  assert len(lines) == 1 and lines[0].startswith("omnistair demo: error: ") and "/nonexistent.onnx" in lines[0]
  assert "Traceback" not in r.stderr and not (tmp_path / "out").exists()


def test_a_recon_model_that_is_not_onnx_is_an_error(tmp_path):
  bad = tmp_path / "model.onnx"
  bad.write_text("not a model")
  r = _demo("--out", str(tmp_path / "out"), "--recon-model", str(bad), timeout=120)
  assert r.returncode == 2 and r.stderr.startswith("omnistair demo: error: ") and str(bad) in r.stderr
  assert len(r.stderr.strip().splitlines()) == 1


def test_a_recon_model_with_no_reconstruct_is_a_usage_error(tmp_path):
  r = _demo("--out", str(tmp_path / "out"), "--no-reconstruct", "--recon-model", str(SHIPPED_MODEL), timeout=120)
  assert r.returncode == 2 and r.stderr.startswith("omnistair demo: error: --recon-model ")
  assert len(r.stderr.strip().splitlines()) == 1


def test_a_malformed_terrain_spec_is_an_error_naming_the_file(tmp_path):
  spec = tmp_path / "bad.yaml"
  spec.write_text("name: x\nfeatures: [\n  - type: stairs\n")
  r = _demo("--out", str(tmp_path / "out"), "--terrain-spec", str(spec), timeout=120)
  assert r.returncode == 2, r.stderr[-2000:]
  lines = r.stderr.strip().splitlines()
  assert len(lines) == 1 and lines[0].startswith("omnistair demo: error: ") and "bad.yaml" in lines[0]


def test_a_terrain_spec_without_stairs_is_an_error(tmp_path):
  spec = tmp_path / "flat.yaml"
  spec.write_text("name: flat\nfeatures: []\n")
  r = _demo("--out", str(tmp_path / "out"), "--terrain-spec", str(spec), timeout=120)
  assert r.returncode == 2, r.stderr[-2000:]
  assert r.stderr.strip() == f"omnistair demo: error: {spec}: the terrain has no stairs feature to walk"


@pytest.mark.slow
def test_demo_on_a_small_course_with_the_shipped_model(tmp_path):
  spec = tmp_path / "two_steps.yaml"
  spec.write_text(SMALL_COURSE)
  out = tmp_path / "out"
  r = _demo("--out", str(out), "--terrain-spec", str(spec))
  assert r.returncode == 0, r.stderr[-3000:]
  m = _strict((out / "metrics.json").read_text())  # no NaN / Infinity anywhere
  sha = file_sha256(SHIPPED_MODEL)
  assert m["recon_model"]["sha256"] == sha and m["machine"]["cpu_model"]
  assert set(m["cell_sets"]) == {"rolling_map", "baseline", "egau", "egau_on_raw_valid"}
  (phase,) = m["phases"].values()
  assert phase["egau"]["coverage"] == 1.0
  assert phase["egau_on_raw_valid"]["coverage"] == phase["rolling_map"]["coverage"] < 1.0
  # On the flat cells the raw map measured, both are scored on the same cells: errors of a few mm.
  assert phase["egau_on_raw_valid"]["f_mae"] < 0.02 and phase["rolling_map"]["f_mae"] < 0.02
  assert "raw map vs EGAU on the same cells" in r.stdout and "EGAU all" in r.stdout
  pngs = sorted(out.glob("*.png"))
  assert [p.name for p in pngs] == ["phase_00_forward_up.png", "timeline.png"]
  for p in pngs:
    text = Image.open(p).text
    assert text[MODEL_KEY] == SHIPPED_MODEL.name and text[MODEL_SHA256_KEY] == sha
    assert m["machine"]["cpu_model"] in text[MACHINE_KEY]


@pytest.mark.slow
def test_without_the_shipped_model_the_demo_skips_reconstruction_with_a_note(tmp_path, monkeypatch, capsys):
  import omnistair.perception.recon_onnx as recon_onnx
  from omnistair.cli.demo import main

  monkeypatch.setattr(recon_onnx, "SHIPPED_MODEL", tmp_path / "absent.onnx")
  spec = tmp_path / "two_steps.yaml"
  spec.write_text(SMALL_COURSE)
  assert main(out=tmp_path / "out", terrain_spec=spec, with_baseline=False) == 0
  err = capsys.readouterr().err
  assert "reconstruction skipped" in err and "absent.onnx" in err
  m = _strict((tmp_path / "out" / "metrics.json").read_text())
  assert m["recon_model"] is None and set(m["cell_sets"]) == {"rolling_map"}
  (phase,) = m["phases"].values()
  assert "egau" not in phase and "baseline" not in phase
  assert Image.open(tmp_path / "out" / "timeline.png").text[MODEL_SHA256_KEY] == "none"
  assert math.isfinite(phase["rolling_map"]["coverage"]) and np.isfinite(m["latency_ms"]["extraction"]["median"])
